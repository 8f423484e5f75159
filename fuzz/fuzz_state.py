"""Fuzz state files and checkpoints (ResponseGrid/TiledGrid.load, load_checkpoint) with atheris.

    python fuzz/fuzz_state.py -max_total_time=60 -timeout=10 -rss_limit_mb=2048 CORPUS_DIR

Seed the corpus with ``python fuzz/seeds.py CORPUS_ROOT`` (or let ``fuzz/run.py`` do both).
"""

import sys

from harness import main

if __name__ == "__main__":
    main("state", sys.argv)
