"""Load this folder's fixture writers under a unique module name (no clash with other tests' helpers)."""

import importlib.util
import sys
from pathlib import Path

_NAME = "unrio_dataset_fixtures"
if _NAME not in sys.modules:
    _spec = importlib.util.spec_from_file_location(_NAME, Path(__file__).with_name("fixtures.py"))
    _mod = importlib.util.module_from_spec(_spec)
    sys.modules[_NAME] = _mod
    _spec.loader.exec_module(_mod)
