"""labelformer_core never imports ray: import every module in a fresh interpreter and check."""

import pkgutil
import subprocess
import sys

import labelformer_core


def test_core_never_imports_ray():
    modules = [m.name for m in pkgutil.walk_packages(labelformer_core.__path__, "labelformer_core.")]
    assert len(modules) > 10
    code = (
        "import sys\n"
        + "".join(f"import {m}\n" for m in modules)
        + ("bad = [m for m in sys.modules if m == 'ray' or m.startswith('ray.')]\nassert not bad, bad\n")
    )
    subprocess.run([sys.executable, "-c", code], check=True)
