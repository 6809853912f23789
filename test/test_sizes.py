"""The package's size rules (docs/testing.md, "Sizes"): no module over 700 lines and no
function over 100, but the numba kernels named here, each with its reason in its docstring."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "viscobeam_ros"
MAX_MODULE_LINES = 700
MAX_FUNCTION_LINES = 100
#: Compiled kernels allowed over the bound (one function each: splitting them costs speed;
#: their docstrings say so).
LONG_KERNELS = {("sim/kernels.py", "advance"), ("sim/block.py", "_run_tile")}


def _modules():
    return sorted(PACKAGE.rglob("*.py"))


def test_no_module_is_over_the_bound():
    long = {str(p.relative_to(PACKAGE)): n for p in _modules()
            if (n := p.read_text().count("\n")) > MAX_MODULE_LINES}
    assert not long, f"modules over {MAX_MODULE_LINES} lines: {long}"


def test_no_function_is_over_the_bound_but_the_named_kernels():
    long = {}
    for path in _modules():
        name = str(path.relative_to(PACKAGE))
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES and (name, node.name) not in LONG_KERNELS:
                    long[f"{name}:{node.name}"] = lines
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: {long}"


def test_the_named_kernels_say_why_they_are_long():
    for name, function in LONG_KERNELS:
        tree = ast.parse((PACKAGE / name).read_text())
        node = next(n for n in ast.walk(tree)
                    if isinstance(n, ast.FunctionDef) and n.name == function)
        assert "100" in (ast.get_docstring(node) or ""), f"{name}:{function}"
