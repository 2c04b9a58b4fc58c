"""``python -m delaylab.realtime collect|clear|keys``: :mod:`delaylab.runners.collect` (a stable entry point); and
``guard``, which `up` runs (:mod:`delaylab.runners.guard`; it imports the rest only if `up` dies)."""

import sys

if __name__ == "__main__":
    if sys.argv[1:2] == ["guard"]:
        from delaylab.runners import guard

        sys.exit(guard.main(sys.argv[2:]))
    from delaylab.runners.collect import tool_main

    sys.exit(tool_main())
