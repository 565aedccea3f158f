"""The shared helpers of tests/conftest.py (wait_for, node_env, REPO_ROOT, ...), found by path.

``from conftest import ...`` is ambiguous when several test folders have a conftest.py without an
__init__.py (pytest imports each as the module ``conftest``): this picks tests/conftest.py itself.
"""

import importlib.util
import sys
from pathlib import Path

_PATH = Path(__file__).resolve().parents[1] / "conftest.py"


def _root_conftest():
    for module in list(sys.modules.values()):
        file = getattr(module, "__file__", None)
        if file and Path(file).resolve() == _PATH:
            return module
    spec = importlib.util.spec_from_file_location("apc_tests_root_conftest", _PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    sys.modules[spec.name] = module
    return module


_conftest = _root_conftest()
REPO_ROOT = _conftest.REPO_ROOT
NodeProcess = _conftest.NodeProcess
node_env = _conftest.node_env
require_sourced_env = _conftest.require_sourced_env
wait_for = _conftest.wait_for
