"""C from the models' own Python: the subset of Python that the kernels are written in, translated
statement by statement, so the native code does what the interpreter does in the order it does it.

Build-time only (``fmus/build.py``); no FMU imports it. The subset: functions over doubles, longs and
fixed-length double arrays; assignments (tuple assignments evaluate every right side first, as Python
does); ``+=``-style updates; ``if``/``elif``/``else``; ``for i in range(...)``; ``while``; ``a if c else b``;
``and``/``or``/``not``; single comparisons; ``raise E(value)`` (returned as an error code with the
value); calls of other kernel functions and of ``abs``, ``min``, ``max`` (two arguments, with Python's
choice of the first on ties and NaN), ``round`` (of a finite float, its integer used as a number) and
``math.sqrt/cos/sin/tan/exp/log/fmod/copysign/isfinite`` (the libm the interpreter calls); ``**`` of floats
(libm's ``pow``, which CPython's float power calls: a negative base only to an integer power); ``//`` of integers
(floored, as Python's); ``& | ^ >> <<`` of non-negative integers that stay below 2**32. Anything else is
refused with its line, never guessed.

Bit-identity by construction: every operation keeps its operands in the tree's order, fully
parenthesised; literals are written as hexadecimal floats (exact); ``/`` converts to double first
(Python's true division); ``%`` is Python's float modulo (sign of the divisor); the compiler is told
``-ffp-contract=off`` and no fast-math (``fmus/build.py``).
"""

from __future__ import annotations

import ast
import inspect
import math
from dataclasses import dataclass, field

from . import sensors, thrusters
from .auv import CONSTANTS, NU, THRUSTER_FUNCTIONS, model_source, plant_variant
from .kinematics import THETA_MAX

# C99 with the interpreter's rules: a%b takes the divisor's sign (CPython's float_rem), min/max keep the
# first argument unless the second is strictly smaller/larger
PRELUDE = """\
#include <math.h>
#include <stddef.h>

static inline double py_mod(double a, double b) {
    double m = fmod(a, b);
    if (m != 0.0) { if ((b < 0.0) != (m < 0.0)) m += b; }
    else m = copysign(0.0, b);
    return m;
}
static inline double py_min(double a, double b) { return b < a ? b : a; }
static inline double py_max(double a, double b) { return b > a ? b : a; }
static inline long py_floordiv(long a, long b) {
    long q = a / b;
    return (a % b != 0 && ((a < 0) != (b < 0))) ? q - 1 : q;
}
"""

_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*"}
_COMPARE = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
_MATH = {"sqrt", "cos", "sin", "tan", "exp", "log", "fmod", "copysign"}
_BITWISE = {ast.BitAnd: "&", ast.BitOr: "|", ast.BitXor: "^", ast.RShift: ">>", ast.LShift: "<<"}  # of integers
_CONSTANTS = {"pi": math.pi, "inf": math.inf}


class Untranslatable(ValueError):
    """Python outside the kernels' subset."""


@dataclass
class Signature:
    """C types of a function's parameters: 'double', 'long', 'double*' (array, read and written) or
    'const double*'; ``errors`` maps exception names to the nonzero codes the C returns for them
    (the raised value goes to ``*error_value``); ``returns`` names the array a ``return [...]`` fills."""

    params: dict[str, str]
    returns: str | None = None
    errors: dict[str, int] = field(default_factory=dict)
    arrays: dict[str, int] = field(default_factory=dict)  # local arrays and their lengths
    longs: set[str] = field(default_factory=set)  # local integers
    result: str = "code"  # "double": a function whose ``return x`` is its value (and that raises nothing)


def hexfloat(x: float) -> str:
    if not math.isfinite(x):
        return "INFINITY" if x > 0 else "(-INFINITY)" if x < 0 else "NAN"
    return f"({x.hex()})"


class _Function:
    def __init__(self, fn: ast.FunctionDef, sig: Signature, names: dict[str, str], functions: dict[str, Signature]):
        self.fn, self.sig, self.names, self.functions = fn, sig, names, functions
        self.locals: dict[str, str] = {}
        self.temp = 0

    def fail(self, node, why: str):
        raise Untranslatable(f"line {getattr(node, 'lineno', '?')}: {why}: {ast.unparse(node)}")

    # -- expressions ------------------------------------------------------------------------------------
    def kind(self, name: str) -> str:
        if name in self.sig.params:
            return self.sig.params[name]
        if name in self.sig.arrays:
            return "double*"
        return "long" if name in self.sig.longs else "double"

    def integer(self, node) -> bool:
        """Whether an expression is a C long: integer literals and longs under + - * //."""
        if isinstance(node, ast.Constant):
            return type(node.value) is int
        if isinstance(node, ast.Name):
            return self.kind(node.id) == "long" or self.names.get(node.id, "").endswith("L")
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub, ast.Mult, ast.FloorDiv, *_BITWISE)):
            return self.integer(node.left) and self.integer(node.right)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "int":
            return True
        if isinstance(node, ast.IfExp):
            return self.integer(node.body) and self.integer(node.orelse)
        return False

    def expr(self, node) -> str:
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool):
                return "1" if node.value else "0"
            if isinstance(node.value, int):
                return f"{node.value}L"
            if isinstance(node.value, float):
                return hexfloat(node.value)
            self.fail(node, "a constant that is not a number")
        if isinstance(node, ast.Name):
            return self.names.get(node.id, node.id)
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "math" \
                and node.attr in _CONSTANTS:
            return hexfloat(_CONSTANTS[node.attr])
        if isinstance(node, ast.BinOp):
            a, b = self.expr(node.left), self.expr(node.right)
            if type(node.op) in _BINARY:
                return f"({a} {_BINARY[type(node.op)]} {b})"
            if isinstance(node.op, ast.Div):
                return f"((double){a} / (double){b})"
            if isinstance(node.op, ast.Mod):
                return f"py_mod({a}, {b})"
            if isinstance(node.op, ast.Pow):  # CPython's float ** calls libm's pow (a base < 0 only to an integer)
                return f"pow((double){a}, (double){b})"
            if isinstance(node.op, ast.FloorDiv):
                if not (self.integer(node.left) and self.integer(node.right)):
                    self.fail(node, "// of something other than integers")
                return f"py_floordiv({a}, {b})"
            if type(node.op) in _BITWISE:  # of non-negative integers below 2**32 (the generator's words)
                if not (self.integer(node.left) and self.integer(node.right)):
                    self.fail(node, "a bitwise operator on something other than integers")
                return f"({a} {_BITWISE[type(node.op)]} {b})"
            self.fail(node, "an operator outside + - * / % **")
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                return f"(-{self.expr(node.operand)})"
            if isinstance(node.op, ast.Not):
                return f"(!{self.expr(node.operand)})"
            self.fail(node, "a unary operator outside - and not")
        if isinstance(node, ast.Compare):
            if len(node.ops) != 1 or type(node.ops[0]) not in _COMPARE:
                self.fail(node, "a chained or unknown comparison")
            return f"({self.expr(node.left)} {_COMPARE[type(node.ops[0])]} {self.expr(node.comparators[0])})"
        if isinstance(node, ast.BoolOp):
            op = " && " if isinstance(node.op, ast.And) else " || "
            return "(" + op.join(self.expr(v) for v in node.values) + ")"
        if isinstance(node, ast.IfExp):
            return f"({self.expr(node.test)} ? {self.expr(node.body)} : {self.expr(node.orelse)})"
        if isinstance(node, ast.Subscript):
            return f"{self.expr(node.value)}[{self.expr(node.slice)}]"
        if isinstance(node, ast.Call):
            return self.call(node)
        self.fail(node, "an expression outside the kernels' subset")

    def call(self, node: ast.Call) -> str:
        f = node.func
        args = [self.expr(a) for a in node.args]
        if node.keywords:
            self.fail(node, "keyword arguments")
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id == "math":
            if f.attr in _MATH:
                return f"{f.attr}({', '.join(args)})"
            if f.attr == "isfinite":
                return f"isfinite({args[0]})"
            self.fail(node, "a math function the kernels do not use")
        if isinstance(f, ast.Name):
            if f.id == "abs" and len(args) == 1:
                return f"fabs({args[0]})"
            if f.id in ("min", "max") and len(args) == 2:
                return f"py_{f.id}({args[0]}, {args[1]})"
            if f.id == "round" and len(args) == 1:  # of a float, used as a number: half to even, and an integer
                return f"(nearbyint({args[0]}) + 0.0)"  # has no -0.0 (Python's 0 * x is +0.0 for x > 0)
            if f.id == "float" and len(args) == 1:
                return f"((double){args[0]})"
            if f.id == "int" and len(args) == 1:  # of a float: truncates, as C's conversion
                return f"((long){args[0]})"
            if f.id in _MATH:  # bound as math's own functions in a generated model's namespace
                return f"{f.id}({', '.join(args)})"
            if f.id in self.names:
                return f"{self.names[f.id]}({', '.join(args)})"
            if f.id in self.functions and self.functions[f.id].result == "double":
                return f"{f.id}({', '.join(args)})"
        self.fail(node, "a call outside the kernels' subset (a kernel function with an error code is a statement)")

    # -- statements -------------------------------------------------------------------------------------
    def declare(self, name: str, node) -> None:
        if name in self.sig.params or name in self.locals:
            return
        if name in self.names:
            self.fail(node, f"assignment to the constant {name}")
        self.locals[name] = self.kind(name)

    def target(self, node) -> str:
        if isinstance(node, ast.Name):
            self.declare(node.id, node)
            return node.id
        if isinstance(node, ast.Subscript):
            return self.expr(node)
        self.fail(node, "an assignment target outside names and items")

    def assign(self, targets, value, node, pad: str) -> list[str]:
        if isinstance(targets, ast.Tuple):
            # a, b = c, d: both right sides first, as Python evaluates them; an array unpacks by index
            if isinstance(value, ast.Tuple):
                values = [self.expr(v) for v in value.elts]
            elif isinstance(value, ast.Name) and self.kind(value.id).endswith("*"):
                values = [f"{value.id}[{i}]" for i in range(len(targets.elts))]
            else:
                self.fail(node, "a tuple assignment from something other than a tuple or an array")
            if len(values) != len(targets.elts):
                self.fail(node, "a tuple assignment of unequal lengths")
            lines, temps = [], []
            for v in values:
                self.temp += 1
                temps.append(f"t{self.temp}_")
                lines.append(f"{pad}const double {temps[-1]} = {v};")
            return lines + [f"{pad}{self.target(t)} = {tmp};" for t, tmp in zip(targets.elts, temps)]
        if isinstance(targets, ast.Name) and targets.id in self.sig.arrays:
            self.declare(targets.id, node)
            n = self.sig.arrays[targets.id]
            if isinstance(value, ast.List) and len(value.elts) == n:
                return [f"{pad}{targets.id}[{i}] = {self.expr(v)};" for i, v in enumerate(value.elts)]
            if isinstance(value, ast.BinOp) and isinstance(value.op, ast.Mult) and isinstance(value.left, ast.List) \
                    and len(value.left.elts) == 1:
                return [f"{pad}for (long i_ = 0; i_ < {n}; i_++) {targets.id}[i_] = {self.expr(value.left.elts[0])};"]
            self.fail(node, f"array {targets.id} assigned other than a list of {n} or [x] * {n}")
        return [f"{pad}{self.target(targets)} = {self.expr(value)};"]

    def body(self, statements, depth: int) -> list[str]:
        pad = "    " * depth
        lines = []
        for s in statements:
            if isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant) and isinstance(s.value.value, str):
                continue  # a docstring
            if isinstance(s, ast.Assign):
                if len(s.targets) != 1:
                    self.fail(s, "a chained assignment")
                lines += self.assign(s.targets[0], s.value, s, pad)
            elif isinstance(s, ast.AnnAssign) and s.value is not None:
                lines += self.assign(s.target, s.value, s, pad)
            elif isinstance(s, ast.AugAssign) and type(s.op) in _BINARY:
                target = self.target(s.target)
                lines.append(f"{pad}{target} = ({target} {_BINARY[type(s.op)]} {self.expr(s.value)});")
            elif isinstance(s, ast.If):
                lines.append(f"{pad}if ({self.expr(s.test)}) {{")
                lines += self.body(s.body, depth + 1)
                if s.orelse:
                    lines.append(f"{pad}}} else {{")
                    lines += self.body(s.orelse, depth + 1)
                lines.append(f"{pad}}}")
            elif isinstance(s, ast.For):
                it = s.iter
                if not (isinstance(s.target, ast.Name) and isinstance(it, ast.Call) and isinstance(it.func, ast.Name)
                        and it.func.id == "range" and len(it.args) in (1, 2) and not s.orelse):
                    self.fail(s, "a loop other than for name in range(...)")
                start, stop = (("0L", self.expr(it.args[0])) if len(it.args) == 1
                               else (self.expr(it.args[0]), self.expr(it.args[1])))
                var = s.target.id
                lines.append(f"{pad}for (long {var} = {start}; {var} < {stop}; {var}++) {{")
                lines += self.body(s.body, depth + 1)
                lines.append(f"{pad}}}")
            elif isinstance(s, ast.While):
                if s.orelse:
                    self.fail(s, "a while loop with an else")
                lines.append(f"{pad}while ({self.expr(s.test)}) {{")
                lines += self.body(s.body, depth + 1)
                lines.append(f"{pad}}}")
            elif isinstance(s, ast.Raise):
                exc = s.exc
                if not (isinstance(exc, ast.Call) and isinstance(exc.func, ast.Name) and exc.func.id in self.sig.errors
                        and len(exc.args) == 1):
                    self.fail(s, "a raise of an exception the signature does not map to a code")
                lines.append(f"{pad}*error_value = {self.expr(exc.args[0])}; return {self.sig.errors[exc.func.id]};")
            elif isinstance(s, ast.Return):
                if self.sig.result == "double":
                    lines.append(f"{pad}return {self.expr(s.value)};")
                elif s.value is None:
                    lines.append(f"{pad}return 0;")
                elif isinstance(s.value, ast.List) and self.sig.returns:
                    out = ast.Tuple([ast.Subscript(ast.Name(self.sig.returns), ast.Constant(i))
                                     for i in range(len(s.value.elts))])
                    lines += self.assign(out, ast.Tuple(s.value.elts), s, pad) + [f"{pad}return 0;"]
                else:
                    self.fail(s, "a return of something other than a list into the signature's array")
            elif isinstance(s, ast.Expr) and isinstance(s.value, ast.Call) and isinstance(s.value.func, ast.Name) \
                    and self.functions.get(s.value.func.id, Signature({})).result == "code":
                args = ", ".join([*(self.expr(a) for a in s.value.args), "error_value"])
                lines.append(f"{pad}{{ const int code_ = {s.value.func.id}({args}); if (code_) return code_; }}")
            elif isinstance(s, ast.Pass):
                continue
            else:
                self.fail(s, "a statement outside the kernels' subset")
        return lines

    def prototype(self, prefix: str) -> str:
        params = [f"{t} {n}" for n, t in self.sig.params.items()]
        if self.sig.result == "double":
            return f"{prefix}double {self.fn.name}({', '.join(params)})"
        return f"{prefix}int {self.fn.name}({', '.join(params + ['double *error_value'])})"

    def c(self, prefix: str) -> str:
        body = self.body(self.fn.body, 1)
        declarations = []
        for name, kind in self.locals.items():
            if kind == "double*":
                declarations.append(f"    double {name}[{self.sig.arrays[name]}];")
            else:
                declarations.append(f"    {kind} {name} = 0;")
        end = "" if self.sig.result == "double" else "\n    return 0;"
        return f"{self.prototype(prefix)} {{\n" + "\n".join(declarations + body) + end + "\n}\n"


def module_constants(modules) -> dict[str, str]:
    """The modules' upper-case numbers (array offsets, codes, limits) as C literals, for ``translate``'s names."""
    names: dict[str, str] = {}
    for module in modules:
        for name, value in vars(module).items():
            if name.isupper() and type(value) in (int, float):
                literal = f"{value}L" if type(value) is int else hexfloat(value)
                if names.setdefault(name, literal) != literal:
                    raise Untranslatable(f"{name} means two numbers in the kernel's modules")
    return names


def translate(source: str, signatures: dict[str, Signature], names: dict[str, str] | None = None,
              exported: tuple[str, ...] = ()) -> str:
    """C for the functions of ``source`` named in ``signatures`` (each returns 0, or an error code with
    ``*error_value`` set). ``names`` maps Python names to C expressions (constants read from a parameter
    array); the functions in ``exported`` are called from outside the library through their frames (:func:`frame`),
    and nothing else is visible."""
    tree = ast.parse(source)
    functions = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    missing = set(signatures) - set(functions)
    if missing:
        raise Untranslatable(f"no function {sorted(missing)} in the source")
    translated = {name: _Function(functions[name], sig, names or {}, signatures) for name, sig in signatures.items()}
    prototypes = [f"{f.prototype('static ')};" for f in translated.values()]
    if any(signatures[name].result != "code" for name in exported):
        raise Untranslatable("an exported function returns a code (its frame holds the error value)")
    frames = [frame(name, signatures[name]) for name in exported]
    return "\n".join(prototypes + [""] + [f.c("static ") for f in translated.values()] + frames)


def frame(name: str, sig: Signature) -> str:
    """C of ``name``'s frame entry point, ``<name>_frame``: one argument, a structure of the parameters in their
    order (8-byte fields on the platforms we build for) with the error value after them, which the caller fills
    and reads (plant/native.py, framed). ctypes converts each argument of a call anew, about 0.4 us apiece; a
    call with one address costs about as much as one argument."""
    fields = "".join(f" {kind} {param};" for param, kind in sig.params.items())
    args = ", ".join([*(f"f->{param}" for param in sig.params), "&f->error_value"])
    return (f"struct {name}_frame {{{fields} double error_value; }};\n"
            f"__attribute__((visibility(\"default\"))) int {name}_frame(struct {name}_frame *f) "
            f"{{ return {name}({args}); }}\n")


# -- the plant's kernel: the RK4 advance of plant/auv.py, one C function per variant of its text --------------
# Its constants are not literals here but read from an array the interpreter fills per vehicle (native.py):
# k[0..35] the mass matrix M row by row, k[36..71] M^-1, then plant.auv.CONSTANTS in order.
_SPARSE_ROW = """
/* row i of k's 6x6 matrices times x, zero entries left out, summed left to right: what
   plant.auv.sparse_products writes as text for the interpreter */
static inline double sparse_row(const double *k, int i, double x0, double x1, double x2, double x3,
                                double x4, double x5) {
    const double *c = k + 6 * i;
    const double x[6] = {x0, x1, x2, x3, x4, x5};
    double acc = 0.0;
    int first = 1;
    for (int j = 0; j < 6; j++) {
        if (c[j] != 0.0) {
            acc = first ? c[j] * x[j] : acc + c[j] * x[j];
            first = 0;
        }
    }
    return acc;
}
"""


def plant_source() -> str:
    """C for every variant of the plant's ``advance`` (plant.auv.model_source), translated from its text, and
    the thrusters' functions it calls (plant.thrusters)."""
    products = {name: f"SPARSE_ROW({i}, {', '.join(NU)})"
                for i, name in enumerate(("a0", "a1", "a2", "b0", "b1", "b2"))}
    products.update((f"M_inv{i}", f"SPARSE_ROW({6 + i}, {', '.join(f'F{j}' for j in range(6))})") for i in range(6))
    names = {name: f"k[{72 + i}]" for i, name in enumerate(CONSTANTS)}
    names.update(THETA_MAX=hexfloat(THETA_MAX), SPARSE_ROW="SPARSE_ROW", **module_constants([thrusters, sensors]))
    C, A = "const double*", "double*"
    signatures = {
        "thrusters_command": Signature({"tp": C, "ts": A, "tau": C, "command": A},
                                       longs={"m", "top", "lo", "hi", "mid", "k"}),
        "thrusters_substep": Signature({"tp": C, "ts": A, "command": C, "t": "double", "body": A},
                                       arrays={"mean": thrusters.MAX_THRUSTERS, "lagged": thrusters.MAX_ORDER},
                                       longs={"m", "n", "x"}),
        "thrusters_output": Signature({"tp": C, "ts": A}, longs={"m", "n"}),
    }
    chain = {"x": C, "noise": C, "sigma": C, "bias": C, "resolution": C, "chain": "long", "state": A, "dt": "double",
             "heave_tau": "double", "y": A}
    signatures.update(
        mt_word=Signature({"mt": A}, longs={"i", "y", "j"}, result="double"),
        mt_random=Signature({"mt": A}, longs={"a", "b"}, result="double"),
        mt_gauss=Signature({"mt": A}, result="double"),
        sense=Signature(chain, errors={"OverflowError": 1}),
        sense_drawn=Signature({"mt": A, **chain, "noise": A}, errors={"OverflowError": 1}),
    )
    sources = [inspect.getsource(getattr(thrusters, name)) for name in THRUSTER_FUNCTIONS]
    sources += [inspect.getsource(getattr(sensors, name)) for name in ("mt_word", "mt_random", "mt_gauss", "sense",
                                                                           "sense_drawn")]
    for payload in (False, True):
        for current in (False, True):
            for thrusted in (False, True):
                name = plant_variant(payload, current, thrusted)
                text = model_source(products, payload, current, thrusted)
                sources.append(text.replace("def advance(", f"def {name}("))
                params = {"k": C, "state": C, "force": C, "n": "long", "h": "double"}
                if thrusted:
                    params.update(tau=C, tp=C, ts=A, t="double", applied=A)
                signatures[name] = Signature({**params, "out": A}, returns="out", errors={"SingularAttitudeError": 1},
                                             arrays={"command": thrusters.MAX_THRUSTERS, "body": 6} if thrusted else {})
    exported = tuple(name for name in signatures if name.startswith("auv_advance") or name == "sense_drawn")
    body = translate("\n\n".join(sources), signatures, names, exported=exported)
    return "\n".join([PRELUDE, _SPARSE_ROW, "#define SPARSE_ROW(i, ...) sparse_row(k, i, __VA_ARGS__)\n", body])
