"""The skeleton pipeline stays readable: no function in armature/skeleton/ is longer than
MAX_LINES, and skeleton_from_curve is a short sequence of named stages."""

import ast
from pathlib import Path

import armature.skeleton

MAX_LINES = 120
PACKAGE = Path(armature.skeleton.__file__).parent


def _functions(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.lineno, node.end_lineno - node.lineno + 1


def test_no_function_in_the_skeleton_package_is_longer_than_120_lines():
    files = sorted(PACKAGE.glob("*.py"))
    assert len(files) > 5  # the package is where we think it is
    long = [f"{p.name}:{line} {name} ({n} lines)" for p in files
            for name, line, n in _functions(p) if n > MAX_LINES]
    assert not long, "functions over 120 lines: " + ", ".join(long)


def test_the_length_check_sees_a_long_function(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_LINES + 5))
    p = tmp_path / "long.py"
    p.write_text(f"def f():\n{body}\n", encoding="utf-8")
    assert [n for _, _, n in _functions(p)] == [MAX_LINES + 6]


def test_skeleton_from_curve_calls_the_named_stages_in_order():
    src = (PACKAGE / "api.py").read_text(encoding="utf-8")
    fn = next(n for n in ast.walk(ast.parse(src))
              if isinstance(n, ast.FunctionDef) and n.name == "skeleton_from_curve")
    calls = [c.func.id for c in sorted((c for c in ast.walk(fn) if isinstance(c, ast.Call)),
                                       key=lambda c: (c.lineno, c.col_offset))
             if isinstance(c.func, ast.Name)]
    stages = ["read_frame", "read_curve_skeleton", "orient", "place_curve_joints",
              "read_surface", "cross_check", "place", "assess"]
    order = [s for s in calls if s in stages]
    assert order == stages
    assert fn.end_lineno - fn.lineno + 1 <= 60
