"""The scene expression language: values (NumPy and UFL) and refusal of everything else."""
import ast
import builtins
import dataclasses
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.scene.expressions import constant_or_parse, parse

VARS = ("t", "x", "y")
FIELD = "inflow.velocity"
MODULE = Path(__file__).resolve().parents[1] / "hopper_fenicsx" / "scene" / "expressions.py"


def values(text, **arrays):
    return parse(text, VARS, FIELD).numpy(**arrays)


# ---------------------------------------------------------------- values with NumPy

def test_sum_of_terms_matches_numpy():
    t, x = np.linspace(0, 2, 7), np.linspace(-1, 1, 7)
    assert np.allclose(values("2*t + sin(pi*x)", t=t, x=x), 2 * t + np.sin(np.pi * x))


def test_where_ramps_then_holds():
    t = np.array([0.0, 0.25, 1.0, 3.0])
    assert np.array_equal(values("where(t < 1, t, 1)", t=t), [0.0, 0.25, 1.0, 1.0])
    assert np.array_equal(values("min(t, 1)*1000", t=t), [0.0, 250.0, 1000.0, 1000.0])
    assert np.array_equal(values("max(t, 1)", t=t), [1.0, 1.0, 1.0, 3.0])


@pytest.mark.parametrize("text, expected", [
    ("-x**2", -9.0), ("-(x**2)", -9.0), ("(-x)**2", 9.0), ("2**-1", 0.5), ("-x", -3.0),
    ("--x", 3.0), ("+x", 3.0), ("1 + 2*x", 7.0), ("(1 + 2)*x", 9.0), ("x/2", 1.5),
    ("2**3**2", 512.0), ("x - 1 - 1", 1.0), ("7", 7.0), ("1_000", 1000.0), ("0.5e1", 5.0),
    ("e", np.e), ("pi", np.pi), ("sqrt(abs(-x*3))", 3.0), ("log(exp(x))", 3.0),
    ("tanh(0)", 0.0), ("cos(0) + tan(0)", 1.0), ("where(x >= 3, 1, 2)", 1.0),
    ("where(x > 3, 1, 2)", 2.0), ("where(x <= 3, 1, 2)", 1.0),
])
def test_precedence_and_functions(text, expected):
    result = values(text, x=3.0)
    assert result.shape == () and result.dtype == float
    assert result == pytest.approx(expected)


def test_constants_and_integer_literal():
    three = parse("3", VARS, FIELD)
    assert three.is_constant and three.variables_used == frozenset()
    assert three.value() == 3.0 and type(three.value()) is float
    assert parse("2*pi", VARS, FIELD).value() == pytest.approx(2 * np.pi)
    # a constant still broadcasts to the shape of the arrays it is given
    assert np.array_equal(three.numpy(t=np.zeros(4)), np.full(4, 3.0))


def test_variables_used_str_and_immutability():
    expr = parse("  t*x + 1 ", VARS, FIELD)
    assert expr.variables_used == frozenset({"t", "x"}) and not expr.is_constant
    assert str(expr) == "t*x + 1"
    with pytest.raises(dataclasses.FrozenInstanceError):
        expr.source = "y"
    with pytest.raises(SceneError) as err:
        expr.value()
    assert err.value.field == FIELD and "t, x" in err.value.message


def test_broadcasting():
    result = values("t + x", t=np.array([0.0, 1.0])[:, None], x=np.array([0.0, 10.0, 20.0]))
    assert result.shape == (2, 3) and result[1, 2] == 21.0
    assert values("y", t=np.zeros(5), y=2.0).shape == (5,)
    assert values("t*0 + 1", t=[1, 2]).dtype == float  # int lists come back as floats


def test_non_finite_is_quiet_but_check_finite_refuses():
    expr = parse("1/x + log(x + 1)", VARS, FIELD)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a NumPy RuntimeWarning would fail the test
        result = expr.numpy(x=np.array([1.0, 0.0, -2.0]))
    assert np.isfinite(result[0]) and not np.isfinite(result[1:]).any()
    assert np.allclose(expr.check_finite("f", x=[1.0, 2.0]), [1 + np.log(2), 0.5 + np.log(3)])
    with pytest.raises(SceneError) as err:
        expr.check_finite("walls.inflow", t=1.0, x=np.array([1.0, 0.0]))
    assert err.value.field == "walls.inflow"
    assert "not finite at t=1, x=0" in err.value.message
    assert "inf" in str(values("10**400**2", x=1.0))  # overflow is inf, not a hang


def test_unknown_or_missing_arrays_are_a_programming_error():
    expr = parse("t + x", VARS, FIELD)
    with pytest.raises(TypeError):
        expr.numpy(t=1.0)
    with pytest.raises(TypeError):
        expr.numpy(t=1.0, x=1.0, q=2.0)


# ---------------------------------------------------------------- plain numbers

@pytest.mark.parametrize("value, source", [(3, "3"), (0.5, "0.5"), (np.float64(-2.0), "-2.0"),
                                           (np.int64(4), "4")])
def test_constant_or_parse_accepts_numbers(value, source):
    expr = constant_or_parse(value, VARS, FIELD)
    assert expr.is_constant and expr.value() == float(value) and str(expr) == source


def test_constant_or_parse_accepts_text():
    expr = constant_or_parse("where(t < 2, t/2, 1)", VARS, FIELD)
    assert np.array_equal(expr.numpy(t=[0.0, 1.0, 5.0]), [0.0, 0.5, 1.0])


@pytest.mark.parametrize("value", [float("inf"), float("nan"), -float("inf"), 10**400, True,
                                   False, np.bool_(True), None, [1.0], {"a": 1}, b"1"])
def test_constant_or_parse_refuses(value):
    with pytest.raises(SceneError) as err:
        constant_or_parse(value, VARS, FIELD)
    assert err.value.field == FIELD and "\n" not in err.value.message


# ---------------------------------------------------------------- UFL

def test_ufl_from_floats_evaluates():
    ufl = pytest.importorskip("ufl")
    text = "2*t + sin(pi*x) + where(t < 1, t, 1) - min(t, y)**2 + max(x, y) + sqrt(abs(-y))"
    built = parse(text, VARS, FIELD).ufl(t=0.5, x=2.0, y=1.0)
    assert isinstance(built, ufl.core.expr.Expr)
    assert float(built) == pytest.approx(values(text, t=0.5, x=2.0, y=1.0))
    for text in ("3", "pi", "exp(1) + log(e) + tan(0) + cos(0) + tanh(0)", "2**-1", "-x**2"):
        assert float(parse(text, VARS, FIELD).ufl(x=3.0)) == pytest.approx(values(text, x=3.0))


def test_ufl_on_a_one_cell_mesh():
    """Assembled over the unit interval, the integral of an expression of t and x."""
    pytest.importorskip("dolfinx")
    import ufl
    from dolfinx import fem, mesh
    from mpi4py import MPI
    domain = mesh.create_unit_interval(MPI.COMM_SELF, 1)
    t = fem.Constant(domain, 0.5)
    x = ufl.SpatialCoordinate(domain)[0]
    expr = parse("where(t < 1, t, 1) + 2*x + min(t, 1)*1000", VARS, FIELD)
    form = fem.form(expr.ufl(t=t, x=x) * ufl.dx(domain=domain))
    assert fem.assemble_scalar(form) == pytest.approx(0.5 + 1.0 + 500.0)
    t.value = 3.0  # the same compiled form follows the constant
    assert fem.assemble_scalar(form) == pytest.approx(1.0 + 1.0 + 1000.0)


def test_module_imports_without_ufl_or_dolfinx():
    code = ("import sys; sys.modules.update(ufl=None, dolfinx=None); "
            "import hopper_fenicsx.scene.expressions as m; "
            "print(m.parse('sin(t)', ('t',), 'f').numpy(t=0.0))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=MODULE.parents[2], timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "0.0"


# ---------------------------------------------------------------- refusals

REFUSED = [
    "__import__('os').system('touch FILE')",
    "open('FILE','w').write('x') * 0",
    "().__class__.__bases__[0].__subclasses__()",
    "x.__class__", "[x for x in ()]", "{x for x in ()}", "(x for x in ())", "lambda: 0",
    "'abc'", "b'x'", "f'{t}'", "sin(x, y)", "sin(x=1)", "sin(*x)", "foo(1)", "z + 1",
    "1e400", "9" * 400, "True", "None", "...", "1j", "x if t else y", "import os", "", "  ",
    "x + " * 150 + "x", "(" * 200 + "x" + ")" * 200, "(" * 51 + "x" + ")" * 51,
    "-" * 101 + "x", "-" * 499 + "x", "1+" * 150 + "1", "sin", "min(1)", "max(1, 2, 3)", "where(1, 2)",
    "where(t, 1, 2)", "where(0 < t < 1, t, 1)", "where(t == 1, 0, 1)", "where(t != 1, 0, 1)",
    "t < 1", "t is x", "x; y", "t @ x", "t // 2", "t % 2", "t ^ 2", "t & x", "t << 1", "~t",
    "not t", "t and x", "a.b", "x[0]", "(1, 2)", "[1]", "{1: 2}", "(x := 1)", "sin(x)(1)",
    "pi()", "e(1)", "x.real", "eval('1')", "exec('1')", "getattr(x, 'y')", "(yield)",
    "await x", "x\n+ y", "t\x00", "x = 1", "@t",
]


@pytest.mark.parametrize("template", REFUSED)
def test_refused(template, tmp_path, monkeypatch):
    sentinel = tmp_path / "sentinel"
    text = template.replace("FILE", str(sentinel))

    def forbidden(*args, **kwargs):
        raise AssertionError("the expression module must never run eval/exec")

    monkeypatch.setattr(builtins, "eval", forbidden)
    monkeypatch.setattr(builtins, "exec", forbidden)
    with pytest.raises(SceneError) as err:
        parse(text, VARS, FIELD).numpy(t=1.0, x=1.0, y=1.0)  # .numpy: in case parse let it by
    assert err.value.field == FIELD
    message = err.value.message
    assert message and "\n" not in message and "\r" not in message and len(message) < 300
    assert str(err.value) == f"{FIELD}: {message}"
    assert not sentinel.exists()


def test_enough_refusals():
    assert len(set(REFUSED)) == len(REFUSED) >= 30


@pytest.mark.parametrize("text, message", [
    ("z + 1", "unknown name 'z' (allowed: t, x, y, pi, e)"),
    ("foo(1)", "unknown function 'foo' (allowed: sin, cos, tan, exp, log, sqrt, abs, tanh, "
               "min, max, where)"),
    ("sin(x, y)", "sin takes 1 argument, got 2"),
    ("min(1)", "min takes 2 arguments, got 1"),
    ("sin", "'sin' is a function: call it as sin(...)"),
    ("t // 2", "operator '//' is not allowed (allowed: + - * / **)"),
    ("x.__class__", "attribute access 'x.__class__' is not allowed"),
    ("1e400", "number '1e400' is not finite"),
    ("True", "bool literal True is not allowed (only real numbers)"),
    ("t < 1", "comparison 't < 1' is only allowed as the first argument of where(cond, a, b)"),
    ("", "empty expression"),
])
def test_refusal_messages(text, message):
    with pytest.raises(SceneError) as err:
        parse(text, VARS, FIELD)
    assert err.value.message == message


def test_length_and_depth_limits_are_tight():
    text = "x + 1." + "0" * 494
    assert len(text) == 500 and values(text, x=1.0) == 2.0          # 500 characters
    assert values("(" * 50 + "x" + ")" * 50, x=2.0) == 2.0
    assert values("-" * 99 + "x", x=1.0) == -1.0                      # 100 tree levels
    assert values("1+" * 99 + "1") == 100.0
    with pytest.raises(SceneError, match="at most 500"):
        parse("x + " * 125 + "x", VARS, FIELD)


def test_module_never_calls_eval_exec_or_compile():
    """The module's own code names none of the functions that run Python code."""
    tree = ast.parse(MODULE.read_text())
    names = {node.id for node in ast.walk(tree) if isinstance(node, ast.Name)}
    names |= {node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)}
    assert not names & {"eval", "exec", "compile", "__import__", "getattr", "literal_eval"}
