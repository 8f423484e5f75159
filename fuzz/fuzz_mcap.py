"""Fuzz ROS 2 mcap bag folders (respgrid.io.rosbag.read_bag) with atheris.

    python fuzz/fuzz_mcap.py -max_total_time=60 -timeout=10 -rss_limit_mb=2048 CORPUS_DIR

Seed the corpus with ``python fuzz/seeds.py CORPUS_ROOT`` (or let ``fuzz/run.py`` do both).
"""

import sys

from harness import main

if __name__ == "__main__":
    main("mcap", sys.argv)
