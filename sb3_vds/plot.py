"""``python -m sb3_vds.plot``: the plotting CLI, :mod:`sb3_vds.tools.plot` (this path stays the command's)."""

import importlib
import sys

if __name__ == "__main__":
    from sb3_vds.tools.plot import main

    sys.exit(main())
else:
    sys.modules[__name__] = importlib.import_module("sb3_vds.tools.plot")
