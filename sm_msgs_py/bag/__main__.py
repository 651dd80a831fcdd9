"""``python -m sm_msgs_py.bag``: the sm-bag command line (sm_msgs_py.bag.cli)."""
from .cli import main

if __name__ == "__main__":
    raise SystemExit(main())
