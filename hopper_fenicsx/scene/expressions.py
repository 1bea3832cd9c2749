"""A small, safe expression language for scene files.

Scene files are data that people send each other, so nothing in them is ever executed as
Python: the text is parsed with `ast.parse(mode="eval")` only to get a syntax tree, the tree
is checked against a strict whitelist and copied into this module's own node classes, and
those are interpreted by hand (with NumPy or UFL); no eval, exec or compile. What the
language accepts and refuses, and why: docs/scene-language.md, "What an expression may hold".
"""
from __future__ import annotations

import ast
import dataclasses
import math
import numbers
import operator
import warnings

import numpy as np

from hopper_fenicsx.errors import SceneError

MAX_LENGTH = 500  # a scene expression is a formula, not a program
MAX_NESTING = 50  # brackets: bounds the parser's own recursion
MAX_DEPTH = 100   # tree levels: bounds our recursion ("a + b + ..." is one level per term)
CONSTANTS = {"pi": math.pi, "e": math.e}
FUNCTIONS = {"sin": 1, "cos": 1, "tan": 1, "exp": 1, "log": 1, "sqrt": 1, "abs": 1,
             "tanh": 1, "min": 2, "max": 2, "where": 3}  # name -> fixed arity
_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
_UNARY = {ast.UAdd: "pos", ast.USub: "neg"}
_COMPARE = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">="}
# Spellings of refused operators, only so that the message can name them.
_OTHER_OPS = {ast.FloorDiv: "//", ast.Mod: "%", ast.MatMult: "@", ast.LShift: "<<",
              ast.RShift: ">>", ast.BitOr: "|", ast.BitXor: "^", ast.BitAnd: "&",
              ast.Not: "not", ast.Invert: "~", ast.Eq: "==", ast.NotEq: "!=", ast.Is: "is",
              ast.IsNot: "is not", ast.In: "in", ast.NotIn: "not in"}
_KINDS = {ast.Attribute: "attribute access", ast.Subscript: "indexing", ast.Lambda: "lambda",
          ast.ListComp: "comprehension", ast.SetComp: "comprehension",
          ast.DictComp: "comprehension", ast.GeneratorExp: "comprehension",
          ast.IfExp: "conditional", ast.BoolOp: "boolean operator",
          ast.List: "list", ast.Tuple: "tuple", ast.Set: "set", ast.Dict: "dict",
          ast.JoinedStr: "f-string", ast.NamedExpr: "assignment",
          ast.Starred: "*-unpacking", ast.Await: "await", ast.Yield: "yield"}


@dataclasses.dataclass(frozen=True)
class Node:
    """Our own immutable tree: only what the whitelist admits can be represented at all.
    `op` is "num" (`value` is a float), "var" (`value` is the name), "neg", "pos",
    a binary operator or comparison ("+", "<", ...) or a function name; `args` the operands."""
    op: str
    args: tuple = ()
    value: object = None


def _finite(value):
    """float(value), or None if it is not finite (also for ints beyond float range)."""
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def _one_line(text: str, limit: int = 60) -> str:
    text = " ".join(text.split())  # SceneError messages stay on one line
    return text if len(text) <= limit else text[:limit - 3] + "..."


class _Builder:
    """Checks an `ast` tree against the whitelist and converts it to our nodes."""

    def __init__(self, text, variables, field):
        self.text, self.variables, self.field = text, variables, field

    def refuse(self, message):
        raise SceneError(self.field, message)

    def segment(self, node):
        return repr(_one_line(ast.get_source_segment(self.text, node) or "?"))

    def build(self, node, depth=0):
        if depth > MAX_DEPTH:
            self.refuse(f"expression has more than {MAX_DEPTH} nested operations")
        depth += 1
        if isinstance(node, ast.Constant):
            value = node.value
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                self.refuse(f"{type(value).__name__} literal {_one_line(repr(value), 30)} is "
                            "not allowed (only real numbers)")
            if _finite(value) is None:
                self.refuse(f"number {self.segment(node)} is not finite")
            return Node("num", value=_finite(value))
        if isinstance(node, ast.Name):
            if node.id in self.variables:
                return Node("var", value=node.id)
            if node.id in CONSTANTS:
                return Node("num", value=CONSTANTS[node.id])
            if node.id in FUNCTIONS:
                self.refuse(f"'{node.id}' is a function: call it as {node.id}(...)")
            allowed = ", ".join((*self.variables, *CONSTANTS))
            self.refuse(f"unknown name {node.id!r} (allowed: {allowed})")
        if isinstance(node, (ast.UnaryOp, ast.BinOp)):
            unary = isinstance(node, ast.UnaryOp)
            allowed = _UNARY if unary else _BINARY
            if type(node.op) not in allowed:
                self.refuse(f"operator {_OTHER_OPS.get(type(node.op), '?')!r} is not allowed "
                            f"(allowed: {'unary + -' if unary else '+ - * / **'})")
            operands = (node.operand,) if unary else (node.left, node.right)
            return Node(allowed[type(node.op)], tuple(self.build(o, depth) for o in operands))
        if isinstance(node, ast.Call):
            return self.call(node, depth)
        if isinstance(node, ast.Compare):
            self.refuse(f"comparison {self.segment(node)} is only allowed as the first "
                        "argument of where(cond, a, b)")
        kind = _KINDS.get(type(node), type(node).__name__)
        hint = " (use where(cond, a, b))" if isinstance(node, ast.IfExp) else ""
        self.refuse(f"{kind} {self.segment(node)} is not allowed{hint}")

    def call(self, node, depth):
        if not isinstance(node.func, ast.Name):
            self.refuse(f"call of {self.segment(node.func)} is not allowed (only functions "
                        "called by plain name)")
        name = node.func.id
        if name not in FUNCTIONS:
            self.refuse(f"unknown function {name!r} (allowed: {', '.join(FUNCTIONS)})")
        if node.keywords:
            self.refuse(f"keyword arguments are not allowed in {name}(...)")
        if any(isinstance(arg, ast.Starred) for arg in node.args):
            self.refuse(f"*-unpacking is not allowed in {name}(...)")
        arity = FUNCTIONS[name]
        if len(node.args) != arity:
            self.refuse(f"{name} takes {arity} argument{'s' * (arity > 1)}, "
                        f"got {len(node.args)}")
        args = list(node.args)
        first = self.condition(args.pop(0), depth) if name == "where" else None
        rest = tuple(self.build(arg, depth) for arg in args)
        return Node(name, ((first,) + rest) if first else rest)

    def condition(self, node, depth):
        # where() needs a comparison: both NumPy and UFL then agree on what is "true".
        if not isinstance(node, ast.Compare):
            self.refuse(f"the first argument of where must be a comparison such as 't < 1', "
                        f"not {self.segment(node)}")
        if len(node.ops) != 1:
            self.refuse(f"chained comparison {self.segment(node)} is not supported "
                        "(use one of < <= > >= between two operands)")
        op = type(node.ops[0])
        if op not in _COMPARE:
            self.refuse(f"comparison {_OTHER_OPS.get(op, '?')!r} is not allowed "
                        "(allowed: < <= > >=)")
        return Node(_COMPARE[op], (self.build(node.left, depth),
                                   self.build(node.comparators[0], depth)))


def _evaluate(node, env, ops):
    """Interprets our tree; `ops` maps each operation to the NumPy or UFL implementation."""
    if node.op == "num":
        return ops["num"](node.value)
    if node.op == "var":
        return env[node.value]
    return ops[node.op](*(_evaluate(arg, env, ops) for arg in node.args))


def _used(node):
    if node.op == "var":
        return frozenset((node.value,))
    return frozenset().union(*map(_used, node.args))


_ARITHMETIC = {"pos": operator.pos, "neg": operator.neg, "+": operator.add, "-": operator.sub,
               "*": operator.mul, "/": operator.truediv, "**": operator.pow}
_NUMPY = {**_ARITHMETIC, "num": np.float64, "sin": np.sin, "cos": np.cos, "tan": np.tan,
          "exp": np.exp, "log": np.log, "sqrt": np.sqrt, "abs": np.abs, "tanh": np.tanh,
          "min": np.minimum, "max": np.maximum, "where": np.where, "<": np.less,
          "<=": np.less_equal, ">": np.greater, ">=": np.greater_equal}


@dataclasses.dataclass(frozen=True)
class Expression:
    """A validated expression: its source text, our tree, and the variables it may use."""
    source: str
    tree: object
    variables: tuple
    field: str

    def __str__(self):
        return self.source

    @property
    def variables_used(self) -> frozenset:
        return _used(self.tree)

    @property
    def is_constant(self) -> bool:
        return not self.variables_used

    def value(self) -> float:
        if not self.is_constant:
            raise SceneError(self.field, f"{self.source!r} depends on "
                             f"{', '.join(sorted(self.variables_used))}; a constant is needed")
        return float(self.numpy())

    def _env(self, values, convert):
        unknown = set(values) - set(self.variables)
        missing = self.variables_used - set(values)
        if unknown or missing:  # a programming error, not a scene error
            raise TypeError(f"{self.source!r}: unknown {sorted(unknown)}, "
                            f"missing {sorted(missing)}")
        return {name: convert(value) for name, value in values.items()}

    def numpy(self, **arrays) -> np.ndarray:
        env = self._env(arrays, lambda a: np.asarray(a, dtype=float))
        # The caller checks finiteness (see check_finite), so 1/0 or log(-1) stay quiet.
        with np.errstate(all="ignore"):
            result = np.asarray(_evaluate(self.tree, env, _NUMPY), dtype=float)
        shape = np.broadcast_shapes(result.shape, *(a.shape for a in env.values()))
        return np.array(np.broadcast_to(result, shape), dtype=float)

    def check_finite(self, field: str, **arrays) -> np.ndarray:
        values = self.numpy(**arrays)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            index = np.unravel_index(bad[0], values.shape)
            at = ", ".join(f"{name}={np.broadcast_to(a, values.shape)[index]:g}"
                           for name, a in sorted(arrays.items())) or "any point"
            raise SceneError(field, f"{self.source!r} is not finite at {at}")
        return values

    def ufl(self, **symbols):
        import ufl  # lazily: this module must import without dolfinx/ufl
        ops = {**_ARITHMETIC, "num": ufl.as_ufl, "sin": ufl.sin, "cos": ufl.cos,
               "tan": ufl.tan, "exp": ufl.exp, "log": ufl.ln, "sqrt": ufl.sqrt, "abs": abs,
               "tanh": ufl.tanh, "min": ufl.min_value, "max": ufl.max_value,
               "where": ufl.conditional, "<": ufl.lt, "<=": ufl.le, ">": ufl.gt, ">=": ufl.ge}
        # Leaves are wrapped so that the result is always a UFL expression, even for floats.
        result = _evaluate(self.tree, self._env(symbols, ufl.as_ufl), ops)
        # UFL folds constant parts ("1e200 * 1e200", also with a Constant t folded in) into
        # one literal of the generated C, where inf or nan does not compile.
        from ufl.constantvalue import ScalarValue
        from ufl.corealg.traversal import unique_pre_traversal
        for node in unique_pre_traversal(ufl.as_ufl(result)):
            if isinstance(node, ScalarValue) and not math.isfinite(float(node.value())):
                raise SceneError(self.field, f"{_one_line(repr(self.source))} has a constant "
                                 f"part that is not finite ({float(node.value())})")
        return result


def parse(text: str, variables: tuple[str, ...], field: str) -> Expression:
    """Validates `text` (the value of scene key `field`); SceneError if anything is refused."""
    for name in variables:  # variables must not shadow the language's own names
        if not name.isidentifier() or name in CONSTANTS or name in FUNCTIONS:
            raise ValueError(f"bad variable name {name!r}")
    if not isinstance(text, str):
        raise SceneError(field, f"expected a number or an expression, got "
                         f"{type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise SceneError(field, f"expression is {len(text)} characters long "
                         f"(at most {MAX_LENGTH})")
    source = text.strip()  # leading blanks would be an IndentationError
    if not source:
        raise SceneError(field, "empty expression")
    # Bracket nesting adds no tree nodes, but bounds the parser's own recursion.
    depth = deepest = 0
    for char in source:
        depth += (char in "([{") - (char in ")]}")
        deepest = max(deepest, depth)
    if deepest > MAX_NESTING:
        raise SceneError(field, f"brackets nested deeper than {MAX_NESTING} levels")
    try:
        # A SyntaxWarning ("1and t": invalid decimal literal) would be a second line on
        # stderr: as an error it is refused like any other bad syntax.
        with warnings.catch_warnings():
            warnings.simplefilter("error", SyntaxWarning)
            tree = ast.parse(source, mode="eval").body
    except (SyntaxError, SyntaxWarning) as error:
        column = f" at column {error.offset}" if error.offset else ""
        raise SceneError(field, f"invalid syntax in {_one_line(repr(source))}: "
                         f"{_one_line(str(error.msg))}{column}") from None
    except (ValueError, RecursionError, MemoryError) as error:  # e.g. a NUL character
        raise SceneError(field, f"cannot parse {_one_line(repr(source))}: "
                         f"{_one_line(str(error) or type(error).__name__)}") from None
    node = _Builder(source, tuple(variables), field).build(tree)
    return Expression(source, node, tuple(variables), field)


def constant_or_parse(value, variables: tuple[str, ...], field: str) -> Expression:
    """A scene value that is either a plain number or expression text."""
    if isinstance(value, (bool, np.bool_)):
        raise SceneError(field, f"{value!r} is not a number")
    if isinstance(value, numbers.Real):
        number = _finite(value)
        if number is None:
            raise SceneError(field, f"number {_one_line(str(value), 30)} is not finite")
        source = str(int(value)) if isinstance(value, numbers.Integral) else repr(number)
        return Expression(source, Node("num", value=number), tuple(variables), field)
    return parse(value, variables, field)
