"""pytest settings for the docstring examples of pmctl.codegen (not imported by pmctl).

Examples that compile generated C code need a C compiler, and those that build an FMU
also FMPy. As the compiled-code tests in tests/, they run under CI=true (where a missing
compiler fails them) and skip elsewhere when the tool is missing.
"""

import importlib.util
import os

import pytest


def pytest_runtest_setup(item):
    """Skip an example that compiles when its tool is missing (never under CI=true)."""
    examples = getattr(getattr(item, "dtest", None), "examples", None)
    if not examples or os.environ.get("CI", "").lower() == "true":
        return
    source = "".join(example.source for example in examples)
    if "build(" in source or "export_fmu(" in source or "compile_continuous(" in source:
        from pmctl.codegen import find_compiler  # noqa: PLC0415 - only for these items

        if find_compiler() is None:
            pytest.skip("no C compiler (cc, gcc or clang) found to compile the example")
    if "export_fmu(" in source and importlib.util.find_spec("fmpy") is None:
        pytest.skip('FMPy is not installed (pip install ".[deploy]")')
