"""``python -m cloud_node SCENARIO ...``: the cloud process (cloud_node/process.py)."""

import sys

from cloud_node.process import main

sys.exit(main())
