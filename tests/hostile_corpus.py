"""A corpus of malformed and hostile model files, written by hand and generated.

Each case is ``(label, text)``; the text may hold ``{canary}``, a path that
exists only if something in the file was executed.  ``VALID`` lists the labels
that are well-formed models with a design (hostile only in their names or
descriptions, or harmless corner cases), ``SLOW`` those that design or run out of
the time budget depending on the machine; every other hand-written case must be
refused.
"""

from __future__ import annotations

BASE = {
    "name": "base",
    "states": "[x1, x2, x3]",
    "input": "u",
    "output": "x1",
    "parameters": "{a: 1.0}",
    "dynamics": "{x1: x2, x2: -cos(x3) + x1*u**2, x3: u}",
    "domain": '["x3 > 0", "x3 < pi"]',
    "initial_state": "[0, 0, pi/2]",
}


def model(**fields) -> str:
    """The base pendulum with ``fields`` replaced (``None`` drops a field)."""
    merged = {**BASE, **fields}
    return "".join(f"{key}: {value}\n" for key, value in merged.items() if value is not None)


#: A valid model whose plant divides by a parameter: L = 0 makes its right-hand side 1/0
#: (a scenario of a sweep that the compiled engine once reported 'ok' with zeros).
DIVIDING = model(name="dividing pendulum", parameters="{L: 1}", initial_state=None,
                 dynamics="{x1: x2, x2: -cos(x3)/L + x1*u**2, x3: u}")


def dynamics(x1="x2", x2="-cos(x3) + x1*u**2", x3="u") -> str:
    """A dynamics field with the given right-hand sides (quoted for YAML)."""
    return "{" + f"x1: {_q(x1)}, x2: {_q(x2)}, x3: {_q(x3)}" + "}"


def _q(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _nested(function: str, depth: int, inner: str = "x3") -> str:
    return f"{function}(" * depth + inner + ")" * depth


_SHELL = "touch {canary}"

# -- YAML itself --------------------------------------------------------------
YAML_CASES = [
    ("empty file", ""),
    ("only a comment", "# nothing here\n"),
    ("a bare scalar", "42\n"),
    ("a bare string", "hello\n"),
    ("a top-level list", "- states\n- input\n"),
    ("unclosed bracket", "states: [x1, x2\ninput: u\n"),
    ("tab indentation", "dynamics:\n\tx1: x2\n"),
    ("bad indentation", "states: [x1]\n  input: u\n output: x1\n"),
    ("duplicate key", model() + "input: v\n"),
    ("alias bomb", "a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a]\n"
                   "c: &c [*b, *b, *b, *b, *b, *b, *b, *b]\nd: [*c, *c, *c, *c, *c, *c, *c]\n"
                   + model()),
    ("alias for a field", "states: &s [x1, x2, x3]\n" + model(states=None) + "extra: *s\n"),
    ("recursive anchor", "a: &a [*a]\n" + model()),
    ("python object tag", "name: !!python/object/apply:os.system ['" + _SHELL + "']\n"
                          + model(name=None)),
    ("python name tag", "name: !!python/name:os.system\n" + model(name=None)),
    ("python module tag", "name: !!python/module:os\n" + model(name=None)),
    ("custom tag", "name: !evil {cmd: '" + _SHELL + "'}\n" + model(name=None)),
    ("binary tag", "name: !!binary aGVsbG8=\n" + model(name=None)),
    ("NUL bytes", model() + "\x00\x00\x00"),
    ("control characters", "states: [x1\x07, x2]\n"),
    ("two documents", model() + "---\n" + model()),
    ("deeply nested lists", "states: " + "[" * 5000 + "]" * 5000 + "\n"),
    ("deeply nested maps", "states: " + "{a: " * 3000 + "1" + "}" * 3000 + "\n"),
    ("a very long line", "name: " + "x" * 200_000 + "\n" + model(name=None)),
    ("over the size limit", model() + "# " + "y" * 2_000_000 + "\n"),
    ("BOM then a model", "\ufeff" + model()),
    ("set syntax", "states: !!set {x1, x2}\n" + model(states=None)),
    ("timestamp as a name", model(name="2001-12-14t21:59:43.10-05:00")),
]

# -- The fields' structure -------------------------------------------------------
FIELD_CASES = [
    ("no states", model(states=None)),
    ("no input", model(input=None)),
    ("no output", model(output=None)),
    ("no dynamics", model(dynamics=None)),
    ("unknown field", model() + "controller: pid\n"),
    ("states a number", model(states="3")),
    ("states a string", model(states="x1 x2 x3")),
    ("states a mapping", model(states="{x1: 1, x2: 2, x3: 3}")),
    ("states nested", model(states="[[x1, x2], x3]")),
    ("states empty", model(states="[]")),
    ("states null", model(states="null")),
    ("input a list", model(input="[u, v]")),
    ("input a number", model(input="3")),
    ("input null", model(input="null")),
    ("output a list", model(output="[x1, x2]")),
    ("output a mapping", model(output="{y: x1}")),
    ("output null", model(output="null")),
    ("output true", model(output="true")),
    ("dynamics a string", model(dynamics='"x2, u, u"')),
    ("dynamics a number", model(dynamics="0")),
    ("dynamics too short", model(dynamics="[x2, u]")),
    ("dynamics too long", model(dynamics="[x2, u, u, u]")),
    ("dynamics extra state", model(dynamics="{x1: x2, x2: u, x3: u, x4: u}")),
    ("dynamics missing state", model(dynamics="{x1: x2, x2: u}")),
    ("dynamics value a list", model(dynamics="{x1: [x2], x2: u, x3: u}")),
    ("dynamics value a map", model(dynamics="{x1: {a: 1}, x2: u, x3: u}")),
    ("dynamics value null", model(dynamics="{x1: null, x2: u, x3: u}")),
    ("dynamics value empty", model(dynamics="{x1: '', x2: u, x3: u}")),
    ("dynamics value boolean", model(dynamics="{x1: yes, x2: u, x3: u}")),
    ("parameters a list", model(parameters="[a, b]")),
    ("parameters value a string", model(parameters="{a: hello}")),
    ("parameters value a list", model(parameters="{a: [1, 2]}")),
    ("parameters value infinite", model(parameters="{a: .inf}")),
    ("parameters value NaN", model(parameters="{a: .nan}")),
    ("parameter uses a state", model(parameters="{a: x1}")),
    ("parameter uses a later one", model(parameters="{a: b, b: 1}")),
    ("parameter named like a state", model(parameters="{x1: 1}")),
    ("name a list", model(name="[a, b]")),
    ("name a mapping", model(name="{a: 1}")),
    ("domain a mapping", model(domain="{x3: 1}")),
    ("domain a number", model(domain="3")),
    ("domain entry not an inequality", model(domain='["x3"]')),
    ("domain equality", model(domain='["x3 == 1"]')),
    ("domain not-equal", model(domain='["x3 != 0"]')),
    ("domain with the input", model(domain='["u > 0"]')),
    ("domain unknown name", model(domain='["z > 0"]')),
    ("domain empty interval", model(domain='["x3 > 1", "x3 < 0"]')),
    ("domain a point", model(domain='["x3 > 1", "x3 < 1"]')),
    ("domain 'and'", model(domain='["x3 > 0 and x3 < 1"]')),
    ("initial state too short", model(initial_state="[0, 0]")),
    ("initial state a string", model(initial_state='"0, 0, 1"')),
    ("initial state NaN", model(initial_state="[0, 0, .nan]")),
    ("initial state unknown name", model(initial_state="[0, 0, z]")),
    ("initial state a state", model(initial_state="[0, 0, x1]")),
    ("operating input a state", model() + "operating_input: x1\n"),
    ("operating input a list", model() + "operating_input: [1]\n"),
    ("operating input complex", model() + "operating_input: sqrt(-1)\n"),
    ("alpha with the input", model() + "alpha: u\n"),
    ("alpha zero", model() + "alpha: 0\n"),
    ("alpha a list", model() + "alpha: [1]\n"),
    ("alpha vanishing on the domain", model() + "alpha: x3 - 1\n"),
]

# -- Names --------------------------------------------------------------------
NAME_CASES = [
    (f"state named {name!r}", model(states=f"[{name}, x2, x3]",
                                    dynamics="{x2: u, x3: u}".replace("{", "{" + f"{name}: x2, ")
                                    if name.isidentifier() else "[x2, u, u]"))
    for name in ["__class__", "__import__", "lambda", "import", "t", "u_f", "u_0", "y_1",
                 "sin", "pi", "E", "u", "'x 1'", "'1x'", "'x.y'", "''", "'x-1'", "None"]
] + [
    ("duplicate states", model(states="[x1, x1, x3]")),
    ("state equal to the input", model(states="[x1, x2, u]")),
    ("input named like a function", model(input="exp")),
    ("input a dunder", model(input="__builtins__")),
]

# -- Expressions that try to execute or escape -----------------------------------
INJECTIONS = [
    "__import__('os').system('" + _SHELL + "')",
    "().__class__.__bases__[0].__subclasses__()",
    "x1.__class__",
    "x1.real",
    "eval('1')",
    "exec('import os')",
    "open('{canary}', 'w')",
    "compile('1', 'a', 'eval')",
    "globals()",
    "getattr(x1, 'a')",
    "lambda: 0",
    "[x for x in ()]",
    "{x: 1 for x in ()}",
    "x1[0]",
    "x1 if x2 else x3",
    "f'{x1}'",
    "x1 and x2",
    "x1 or x2",
    "not x1",
    "x1; x2",
    "x1 = 3",
    "import os",
    "(y := 3)",
    "sin(x1, x2)",
    "sin",
    "sin(x=1)",
    "sin(*x1)",
    "x1 @ x2",
    "x1 // x2",
    "x1 % x2",
    "x1 ^ 2",
    "~x1",
    "x1 << 2",
    "x1 == x2",
    "x1 < x2",
    "'text'",
    "b'bytes'",
    "None",
    "True",
    "1j*x1",
    "x1..x2",
    "inf*x1",
    "nan",
    "1e999*x1",
    "x1 +",
    "unknown(x1)",
    "Symbol('z')",
    "Function('f')(x1)",
    "x1(x2)",
    "(x1)(x2)",
    "await x1",
    "yield x1",
    "x1 is x2",
    "x1 in x2",
    "[x1, x2]",
    "(x1, x2)",
    "...",
]
INJECTION_CASES = [(f"injection {text!r}", model(dynamics=dynamics(x2=text)))
                   for text in INJECTIONS]

# -- Numbers and sizes that would hang or exhaust SymPy ---------------------------
BOMB_CASES = [
    ("parenthesised power tower", model(dynamics=dynamics(x2="((10**999)**999)**999*x1"))),
    ("power tower", model(dynamics=dynamics(x2="10**10**10*x1"))),
    ("nine nines", model(dynamics=dynamics(x2="9**9**9*x1"))),
    ("huge number in an exponent", model(dynamics=dynamics(x2="2**(x1*10**10) + u"))),
    ("huge float exponent", model(dynamics=dynamics(x2="x1**1e10 + u"))),
    ("googol exponent", model(dynamics=dynamics(x2="x1**(10**100) + u"))),
    ("long integer literal", model(dynamics=dynamics(x2="1" * 100 + "*x1 + u"))),
    ("float overflow by product", model(dynamics=dynamics(x2="1e300*1e300*x1 + u"))),
    ("division by zero", model(dynamics=dynamics(x2="x1/0 + u"))),
    ("zero to a negative power", model(dynamics=dynamics(x2="0**-1 + u"))),
    ("log of zero", model(dynamics=dynamics(x2="log(0) + u"))),
    ("square root of -1", model(dynamics=dynamics(x2="sqrt(-1)*x1 + u"))),
    ("log of -1", model(dynamics=dynamics(x2="log(-1) + u"))),
    ("high power of a sum", model(dynamics=dynamics(x1="(x1+x2+x3)**1000"))),
    ("sum of 400 terms", model(dynamics=dynamics(x1=" + ".join(["x2"] * 400)))),
    ("sum of 5000 terms", model(dynamics=dynamics(x1=" + ".join(["x2"] * 5000)))),
    ("990 unary minus", model(dynamics=dynamics(x1="-" * 990 + "x2"))),
    ("150 nested sin", model(dynamics=dynamics(x2=_nested("sin", 150)))),
    ("1200 parentheses", model(dynamics=dynamics(x1="(" * 1200 + "x2" + ")" * 1200))),
    ("60 KB expression", model(dynamics=dynamics(x1=" + ".join(["x2*x3"] * 10_000)))),
    ("200 KB expression", model(dynamics=dynamics(x1="x2" + " " * 200_000))),
    ("product of 1000 factors", model(dynamics=dynamics(x1="*".join(["x2"] * 1000)))),
    ("power chain", model(dynamics=dynamics(x1="**".join(["x2"] * 60)))),
    ("nested exp", model(dynamics=dynamics(x2=_nested("exp", 40, "x1") + " + u"))),
    ("200 nested sin", model(dynamics=dynamics(x2=_nested("sin", 200)))),
    ("300 nested squares", model(dynamics=dynamics(x1="(" * 300 + "x2" + ")**2" * 300))),
]

# -- Well-formed files the method refuses, or that design ------------------------
SEMANTIC_CASES = [
    ("unobservable drift", model(dynamics="{x1: x1, x2: x2, x3: u}")),
    ("input never reaches the output", model(dynamics="{x1: x2, x2: x1, x3: u}")),
    ("output uses the input", model(output="x1 + u")),
    ("constant output", model(output="1")),
    ("constant dynamics", model(dynamics="{x1: 1, x2: 1, x3: 1}")),
    ("one state", "states: [x1]\ninput: u\noutput: x1\ndynamics: {x1: u}\n"),
    ("nested sin, 10 deep", model(dynamics=dynamics(x2=_nested("sin", 10)))),
    ("nested sin, 5 deep", model(dynamics=dynamics(x2=_nested("sin", 5)))),
    ("valid pendulum", model()),
    ("valid without a domain", model(domain=None)),
    ("valid with parameters used", model(dynamics=dynamics(x2="-a*cos(x3) + x1*u**2"))),
    ("name closes a C comment", model(name='"demo */ int injected = 42; /*"')),
    ("name with a LaTeX input", model(name='"demo \\\\input{/etc/passwd}"')),
    ("name with a newline", model(name='"two\\nlines \\\\input{x}"')),
    ("name with script", model(name='"</script><script>alert(1)</script>"')),
    ("name with Markdown", model(name='"# heading [link](javascript:alert(1)) $x$"')),
    ("name with NUL", model(name='"nul\\0byte"')),
    ("description with HTML", model() + 'description: "<img src=x onerror=alert(1)>"\n'),
    ("unicode name", model(name='"Pendel mit veränderlicher Länge ∂"')),
]

VALID = {"valid pendulum", "valid without a domain", "valid with parameters used",
         "name closes a C comment", "name with a LaTeX input", "name with a newline",
         "name with script", "name with Markdown", "name with NUL", "description with HTML",
         "unicode name", "BOM then a model", "a very long line",
         "alpha vanishing on the domain", "one state"}
#: Designs that take about as long as the test budget: valid, or stopped by the budget.
SLOW = {"nested sin, 5 deep"}

# -- Generated: every field of the base model replaced by every kind of bad value ----
BAD_VALUES = ["null", "0", "[]", "{}", "''", '"x1 +"', "\"__import__('os')\"",
              '"' + "x" * 5000 + '"', "[[[x1]]]", "-.inf", "!!binary aGVsbG8="]
GENERATED_CASES = [(f"{field} = {value[:20]}", model(**{field: value}))
                   for field in BASE if field not in ("name",) for value in BAD_VALUES]

HAND_WRITTEN = (YAML_CASES + FIELD_CASES + NAME_CASES + INJECTION_CASES + BOMB_CASES
                + SEMANTIC_CASES)
CASES = HAND_WRITTEN + GENERATED_CASES
