"""Fuzz map_server YAML and PGM maps (respgrid.io.mapserver.read_map_server) with atheris.

    python fuzz/fuzz_mapserver.py -max_total_time=60 -timeout=10 -rss_limit_mb=2048 CORPUS_DIR

Seed the corpus with ``python fuzz/seeds.py CORPUS_ROOT`` (or let ``fuzz/run.py`` do both).
"""

import sys

from harness import main

if __name__ == "__main__":
    main("mapserver", sys.argv)
