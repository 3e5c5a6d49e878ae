"""`python -m numeric.aot`: compile every kernel with a signature into one extension module.

numba's ahead-of-time compiler (numba.pycc) turns the same Python functions the JIT
compiles into a plain extension module, numeric/_aot_<stamp>.so, that imports in
milliseconds and needs no numba at run time (numeric/jit.py picks it up). scripts/setup runs
this; it takes ~10 s and a C compiler. Without the module (no compiler, a pip install that
did not build it, or an edited source) every command still runs, on numba's JIT.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path

from numeric import jit

HERE = Path(__file__).resolve().parent


def kernel_modules() -> list[str]:
    """Every pure module that declares a kernel with a signature (found by its source text,
    so a new one cannot be left out of the build)."""
    found = []
    for pkg in jit._PURE_PACKAGES:
        for f in sorted((jit._ROOT / pkg).rglob("*.py")):
            if re.search(r"^@kernel\(\"", f.read_text(), re.M):
                found.append(".".join(f.relative_to(jit._ROOT).with_suffix("").parts))
    return found


def build() -> Path:
    """Compile every signed kernel into HERE/<aot_module_name()>.so; remove older builds."""
    os.environ["HIL_KERNELS"] = "jit"   # the builder needs numba's dispatchers, not a module
    jit.aot_module.cache_clear()
    for name in kernel_modules():
        importlib.import_module(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # pycc's pending-deprecation notice
        from numba.pycc import CC

        module = jit.aot_module_name()
        with tempfile.TemporaryDirectory() as tmp:
            cc = CC(module)
            cc.output_dir = tmp
            for export, (f, signature) in sorted(jit.SIGNED.items()):
                cc.export(export, signature)(f)
            cc.compile()
            (built,) = Path(tmp).glob(f"{module}*.so")
            for old in HERE.glob(f"{jit.AOT_PREFIX}*.so"):
                old.unlink()
            target = HERE / built.name
            shutil.move(built, target)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m numeric.aot", description=__doc__.splitlines()[0])
    parser.add_argument("--force", action="store_true", help="rebuild even if the module is up to date")
    args = parser.parse_args(argv)
    if not args.force and jit.aot_module() is not None:
        print(f"numeric/{jit.aot_module_name()}: up to date")
        return 0
    start = time.perf_counter()
    target = build()
    seconds = time.perf_counter() - start
    print(f"{target.relative_to(jit._ROOT)}: {len(jit.SIGNED)} kernels in {seconds:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
