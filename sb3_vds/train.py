"""``python -m sb3_vds.train``: the training CLI, :mod:`sb3_vds.tools.train` (this path stays the command's)."""

import importlib
import sys

if __name__ == "__main__":
    from sb3_vds.tools.train import main

    sys.exit(main())
else:
    sys.modules[__name__] = importlib.import_module("sb3_vds.tools.train")
