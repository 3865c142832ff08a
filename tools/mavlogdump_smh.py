#!/usr/bin/env python3
"""Runs pymavlink's mavlogdump.py with a generated SMH dialect registered as pymavlink's `smh`
dialect, so that `--dialect smh` decodes SMH_ACTUATORS, SMH_CONTROLLER and SMH_HIL_STATE:

  python tools/mavlogdump_smh.py DIALECT.py MAVLOGDUMP.py [mavlogdump's arguments...]

DIALECT.py is the module tools/gen_pymavlink.sh writes (smh.py); MAVLOGDUMP.py is the script
pymavlink installs beside the python that runs this. Used by tests/python/test_log_tools.py
and tools/log_bench.py. Set MAVLINK20=1 for MAVLink 2.
"""

import importlib.util
import runpy
import sys

import pymavlink.dialects.v20 as v20


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    path, script = sys.argv[1], sys.argv[2]
    spec = importlib.util.spec_from_file_location("pymavlink.dialects.v20.smh", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["pymavlink.dialects.v20.smh"] = mod
    spec.loader.exec_module(mod)
    v20.smh = mod
    sys.argv = [script] + sys.argv[3:]
    runpy.run_path(script, run_name="__main__")


if __name__ == "__main__":
    main()
