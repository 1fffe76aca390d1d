"""The restricted expression parser: what it builds, what it refuses, and a seeded fuzz run against an exact oracle.

The fuzz run is short by default (CI).  A long run by hand::

    PLATOON_SMO_FUZZ_ITERATIONS=200000 PLATOON_SMO_FUZZ_SEED=7 python -m pytest -q -p no:xdist tests/common/test_expr.py

The corpus ``tests/fuzz/expr_corpus/`` holds valid entries (``valid_*.txt``, each must parse) and attacks
(``payload_*.txt``, each must be refused); the fuzz run also mutates every corpus entry.
"""

from __future__ import annotations

import os
import random
import signal
from contextlib import contextmanager
from fractions import Fraction
from pathlib import Path

import pytest
import sympy as sp

from platoon_smo.common.errors import ParameterError
from platoon_smo.common.expr import ExprError, parse_expr
from platoon_smo.common.limits import MAX_EXPR_CHARS, MAX_EXPR_DEPTH
from platoon_smo.designer.model_file import KNOWN_SYMBOLS

CORPUS = Path(__file__).resolve().parents[1] / "fuzz" / "expr_corpus"
ITERATIONS = int(os.environ.get("PLATOON_SMO_FUZZ_ITERATIONS", "400"))
SEED = int(os.environ.get("PLATOON_SMO_FUZZ_SEED", "20"))
#: wall-clock bound [s] of one parse in the fuzz run (a parse takes milliseconds; a hang shows as a failure)
PARSE_SECONDS = 5

tau = KNOWN_SYMBOLS["tau"]
SYMS = {"tau": tau}


@contextmanager
def deadline(seconds: int):
    """Fail instead of hanging: SIGALRM after ``seconds``."""
    def boom(signum, frame):
        raise TimeoutError(f"parse took more than {seconds} s")
    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@pytest.mark.parametrize("text, want", [
    ("1", sp.Integer(1)),
    ("-12/5", sp.Rational(-12, 5)),
    ("0.1", sp.Rational(1, 10)),  # exact decimal, never the binary float
    ("1.5e-3", sp.Rational(3, 2000)),
    ("2E+2", sp.Integer(200)),
    (".5", sp.Rational(1, 2)),
    ("5.", sp.Integer(5)),
    ("-2**2", sp.Integer(-4)),  # Python's precedence: -(2**2)
    ("2**-1", sp.Rational(1, 2)),
    ("2^3^2", sp.Integer(512)),  # right-associative
    ("(1 + 2) * 3", sp.Integer(9)),
    ("-1/(r_tau*tau_prev)", -1 / (KNOWN_SYMBOLS["r_tau"] * KNOWN_SYMBOLS["tau_prev"])),
    ("1/tau_hat", 1 / KNOWN_SYMBOLS["tau_hat"]),
    ("tau^2 - tau*tau", sp.Integer(0)),
])
def test_expressions_of_the_grammar_are_built_exactly(text, want):
    got = parse_expr(text, KNOWN_SYMBOLS)
    assert sp.simplify(got - want) == 0 and got.free_symbols == want.free_symbols
    assert not got.atoms(sp.Float)


def test_declared_symbols_keep_their_assumptions():
    e = parse_expr("tau_prev * r_tau", KNOWN_SYMBOLS)
    assert all(s.is_positive for s in e.free_symbols)


@pytest.mark.parametrize("text, needle", [
    ("__import__('os').system('id > pwned.txt')*0+1", "got '__import__' (not a declared symbol"),
    ("__import__", "not a declared symbol"),
    ("tau.__class__", "got '.__class__'"),
    ("().__class__", "got ')'"),
    ("lambda: 1", "got 'lambda' (not a declared symbol"),
    ("tau: 1", "got ': 1'"),
    ("(lambda x: x)(1)", "not a declared symbol"),
    ("tau[0]", "got '[0]'"),
    ("tau(1)", "calls are not part of the grammar"),
    ("exec('1')", "not a declared symbol"),
    ("Symbol('x')", "not a declared symbol"),
    ("E", "not a declared symbol"),  # sympy's names are not names of the grammar
    ("pi", "not a declared symbol"),
    ("'1'", "got \"'1'\""),
    ("1 if 1 else 2", "got 'if'"),
    ("9**9**9**9", "at most 64"),
    ("9^9^9^9", "at most 64"),
    ("2**65", "at most 64"),
    ("2**tau", "not an integer"),
    ("2**(1/2)", "not an integer"),
    ("(tau**60)**60", "folds into an exponent of 3600"),
    ("(((((2*tau)^64)^64)^64)^64)^64", "at most 4096 bits"),  # a coefficient inside the base, multiplied out
    ("-1/tau + 0*((((((2*tau)^64)^64)^64)^64)^64)^64", "at most 4096 bits"),
    ("((tau+1)^64)^64", "folds into an exponent of 4096"),
    ("tau**64*tau**64", "folds into tau_i**128"),
    ("((2**64)**64)**64", "at most 4096 bits"),
    ("1e99999999", "decimal exponent"),
    ("1" * 1300, "at most 4096 bits"),
    ("1/0", "not zero"),
    ("1/(tau - tau)", "not zero"),
    ("0**-1", "non-zero base"),
    ("(" * (MAX_EXPR_DEPTH + 1) + "1" + ")" * (MAX_EXPR_DEPTH + 1), "nested too deeply"),
    ("-" * (MAX_EXPR_DEPTH + 1) + "1", "nested too deeply"),
    ("2" + "**2" * (MAX_EXPR_DEPTH + 1), "nested too deeply"),
    ("1" + "+1" * MAX_EXPR_CHARS, f"at most {MAX_EXPR_CHARS} characters"),
    ("", "empty text"),
    ("1 +", "at the end"),
    ("(1", "expected ')'"),
    ("1)", "got ')'"),
    ("1 2", "got '2'"),
    ("1\n+1", "got '\\n+1'"),
    ("\uff11", "got '\uff11'"),  # a full-width digit is not a digit of the grammar
])
def test_everything_outside_the_grammar_is_refused_in_one_line(text, needle):
    with deadline(PARSE_SECONDS), pytest.raises(ExprError) as exc:
        parse_expr(text, SYMS, "f.toml: A[0][0]")
    msg = str(exc.value)
    assert isinstance(exc.value, ParameterError)  # the CLI's exit status 2
    assert msg.startswith("f.toml: A[0][0]: expected") and "\n" not in msg
    assert needle in msg, msg


def test_a_non_string_is_refused():
    with pytest.raises(ExprError, match="got int"):
        parse_expr(1, SYMS)


def test_corpus_entries():
    names = sorted(CORPUS.glob("*.txt"))
    assert any(p.name.startswith("valid_") for p in names) and any(p.name.startswith("payload_") for p in names)
    for p in names:
        text = p.read_text()
        if p.name.startswith("valid_"):
            parse_expr(text, KNOWN_SYMBOLS)
        else:
            with deadline(PARSE_SECONDS), pytest.raises(ExprError):
                parse_expr(text, KNOWN_SYMBOLS)


# --- the fuzz run -------------------------------------------------------------------------------------

def _random_tree(rng: random.Random, depth: int) -> tuple[str, Fraction]:
    """A random numeric expression of the grammar as text, with its exact value (the oracle)."""
    if depth <= 0 or rng.random() < 0.3:
        k = rng.randrange(4)
        if k == 0:
            n = rng.randrange(0, 1000)
            return str(n), Fraction(n)
        if k == 1:
            a, b = rng.randrange(0, 1000), rng.randrange(0, 100)
            return f"{a}.{b:02d}", Fraction(f"{a}.{b:02d}")
        if k == 2:
            m, e = rng.randrange(1, 100), rng.randrange(-5, 6)
            return f"{m}e{e}", Fraction(m) * Fraction(10) ** e
        text, v = _random_tree(rng, depth - 1)
        return f"({text})", v
    op = rng.choice(["+", "-", "*", "/", "**", "neg"])
    a, va = _random_tree(rng, depth - 1)
    if op == "neg":
        return f"-({a})", -va
    if op == "**":
        n = rng.randrange(-3, 4)
        if va == 0 and n < 0:
            n = -n
        if abs(va.numerator).bit_length() * abs(n) > 512 or va.denominator.bit_length() * abs(n) > 512:
            n = 1
        return f"({a})**({n})" if n < 0 else f"({a})^{n}", va ** n
    b, vb = _random_tree(rng, depth - 1)
    if op == "/" and vb == 0:
        op = "*"
    value = {"+": va + vb, "-": va - vb, "*": va * vb, "/": va / vb if op == "/" else None}[op]
    return f"({a}) {op} ({b})", value


def _mutate(rng: random.Random, text: str) -> str:
    alphabet = "0123456789.eE+-*/^()_ abtu[]'\",:=\\\n\x00\uff11"
    chars = list(text)
    for _ in range(rng.randrange(1, 4)):
        k = rng.randrange(3)
        i = rng.randrange(len(chars) + 1)
        if k == 0:
            chars.insert(i, rng.choice(alphabet))
        elif k == 1 and chars:
            del chars[min(i, len(chars) - 1)]
        elif chars:
            j = rng.randrange(len(chars))
            chars[min(i, len(chars) - 1)], chars[j] = chars[j], chars[min(i, len(chars) - 1)]
    return "".join(chars)


def test_fuzz_random_expressions_equal_their_exact_value():
    rng = random.Random(SEED)
    for _ in range(ITERATIONS):
        text, value = _random_tree(rng, rng.randrange(1, 6))
        with deadline(PARSE_SECONDS):
            try:
                got = parse_expr(text, SYMS)
            except ExprError as exc:  # only a limit may refuse a text of the grammar
                assert "at most" in str(exc), (text, str(exc))
                continue
        assert got == sp.Rational(value.numerator, value.denominator), text


def test_fuzz_mutations_never_escape_the_parser():
    """Any text: a sympy expression or an ExprError, quickly; never another exception, never evaluation."""
    rng = random.Random(SEED + 1)
    seeds = [p.read_text()[:200] for p in sorted(CORPUS.glob("*.txt"))]
    for k in range(ITERATIONS):
        text = _mutate(rng, seeds[k % len(seeds)] if k % 2 else _random_tree(rng, 3)[0])
        with deadline(PARSE_SECONDS):
            try:
                got = parse_expr(text, {"tau": tau, "tau_i": tau, "a": sp.Symbol("a", positive=True)})
            except ExprError as exc:
                assert "\n" not in str(exc)
                continue
        assert isinstance(got, sp.Expr) and got.free_symbols <= {tau, sp.Symbol("a", positive=True)}, text
