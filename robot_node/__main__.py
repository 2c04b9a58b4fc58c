"""``python -m robot_node SCENARIO ...``: the robot process (robot_node/process.py)."""

import sys

from robot_node.process import main

sys.exit(main())
