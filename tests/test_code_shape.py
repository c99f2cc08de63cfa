"""The package's functions take a few structured arguments, not dozens: no function of
`uav_payload_env`, `baselines` or `agents` (the generated model code aside) takes more than 16
parameters, `self` included; the compiled kernels take named tuples (`uav_payload_env.kernels`)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_PARAMETERS = 16
GENERATED = {Path("uav_payload_env/_generated_model.py")}


def _parameter_counts():
    for package in ("uav_payload_env", "baselines", "agents"):
        for path in sorted((ROOT / package).rglob("*.py")):
            relative = path.relative_to(ROOT)
            if relative in GENERATED:
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    args = node.args
                    count = len(args.posonlyargs) + len(args.args) + len(args.kwonlyargs)
                    yield f"{relative}:{node.lineno} {node.name}", count


def test_no_function_takes_more_than_16_parameters():
    wide = {name: count for name, count in _parameter_counts() if count > MAX_PARAMETERS}
    assert not wide, f"functions with more than {MAX_PARAMETERS} parameters: {wide}"


def test_the_count_sees_every_kind_of_parameter():
    tree = ast.parse("def f(a, /, b, *c, d, e=1, **g): pass")
    args = tree.body[0].args
    assert len(args.posonlyargs) + len(args.args) + len(args.kwonlyargs) == 4
