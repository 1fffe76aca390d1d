"""The one reader of arithmetic expressions in data files: a small parser that never evaluates Python.

Design files (the exact T), model files (the matrices) and every other file that holds an expression
are shared between people: their text is untrusted.  ``sympy.sympify`` runs its input as Python
(``"__import__('os').system(...)"`` runs a shell command) and evaluates ``9**9**9**9`` for ever, so no
expression of a file reaches it.  This module tokenizes the text and builds the sympy object by
recursive descent, one node at a time, over this grammar::

    expr   := term (("+" | "-") term)*
    term   := unary (("*" | "/") unary)*
    unary  := ("+" | "-") unary | power
    power  := atom (("**" | "^") unary)?          right-associative, as in Python
    atom   := NUMBER | NAME | "(" expr ")"
    NUMBER := digits ["." digits] [("e" | "E") ["+" | "-"] digits]   (also ".5", "5.")

Numbers are exact (``0.1`` is the Rational 1/10, never a binary float); a NAME must be one of the
symbols the caller declares (each maps to a sympy expression with its assumptions, e.g. a positive
Symbol); ``/`` of two numbers is a Rational.  Everything is bounded by a named limit of
:mod:`.limits`: the length of the text (:data:`~.limits.MAX_EXPR_CHARS`), the nesting of parentheses,
signs and powers (:data:`~.limits.MAX_EXPR_DEPTH`), the size of an exponent
(:data:`~.limits.MAX_EXPR_EXPONENT`, also of a power in the result, e.g. ``(x^9)^9``), the exponent of
a number's decimal notation (:data:`~.limits.MAX_EXPR_DECIMAL_EXPONENT`) and the size of every exact
number (:data:`~.limits.MAX_EXPR_BITS`, over every coefficient and exponent of the base, checked before a power
is computed, as the folded exponent is).  Anything else (a call,
an attribute, a subscript, a string, a lambda, an unknown name, a division by zero) raises
:class:`ExprError` naming what was expected and where.

Examples
--------
>>> import sympy as sp
>>> tau = sp.Symbol("tau", positive=True)
>>> parse_expr("-1/(2*tau)^2 + 0.5", {"tau": tau})
1/2 - 1/(4*tau**2)
>>> parse_expr("__import__('os')", {}, "d.json: T[0][0]")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
platoon_smo.common.expr.ExprError: d.json: T[0][0]: expected a number, ... got '__import__' (not a declared symbol; ...)
>>> parse_expr("9**9**9**9", {})  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
platoon_smo.common.expr.ExprError: expected an integer exponent of absolute value at most 64 ...; got 387420489 (...)
"""

from __future__ import annotations

import re
from collections.abc import Mapping

from .errors import ParameterError
from .limits import MAX_EXPR_BITS, MAX_EXPR_CHARS, MAX_EXPR_DECIMAL_EXPONENT, MAX_EXPR_DEPTH, MAX_EXPR_EXPONENT

__all__ = ["parse_expr", "ExprError", "GRAMMAR"]

#: the grammar in one line, for messages
GRAMMAR = "numbers, declared symbols, + - * /, integer powers (** or ^) and parentheses"

_TOKEN = re.compile(r"""
    (?P<ws>[ \t]+)
  | (?P<num>(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?)
  | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<op>\*\*|[-+*/^()])
""", re.X)


class ExprError(ParameterError):
    """An expression of a data file is outside the grammar or a limit (a ParameterError: exit status 2)."""


def _tokens(text: str) -> list[tuple[str, str, int]]:
    out, pos = [], 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:  # reported when the parser reaches it: an earlier error is named first
            out.append(("bad", text[pos:pos + 20], pos))
            break
        kind = m.lastgroup
        if kind != "ws":
            out.append((kind, m.group(), pos))
        pos = m.end()
    return out


def _bits(x) -> int:
    """Bits of the largest numerator or denominator of any exact number in ``x`` (its coefficients and its
    exponents too: ``2*tau`` has 2 bits, so its 64th power is refused before sympy multiplies the coefficient out).

    >>> import sympy as sp
    >>> _bits(sp.Rational(3, 1024)), _bits(2**64 * sp.Symbol("t") ** 3)
    (11, 65)
    """
    import sympy as sp

    if isinstance(x, sp.Rational):
        return max(int(x.p).bit_length(), int(x.q).bit_length())
    if not isinstance(x, sp.Basic):
        return 0
    return max((max(int(a.p).bit_length(), int(a.q).bit_length()) for a in x.atoms(sp.Rational)), default=0)


def _folded_exponent(base, n: int) -> int:
    """The largest |integer exponent| a power inside ``base`` reaches in ``base ** n`` (sympy folds (x^a)^n into
    x^(a n)); |n| for a base without powers."""
    import sympy as sp

    worst = abs(n)
    if isinstance(base, sp.Basic):
        for node in sp.preorder_traversal(base):
            if node.is_Pow and node.exp.is_Integer:
                worst = max(worst, abs(int(node.exp) * n))
    return worst


class _Parser:
    def __init__(self, text: str, symbols: Mapping):
        import sympy as sp

        self.sp = sp
        self.text = text
        self.toks = _tokens(text)
        self.k = 0
        self.depth = 0
        self.symbols = symbols

    # ---------------------------------------------------------------- helpers
    def peek(self) -> tuple[str, str, int] | None:
        return self.toks[self.k] if self.k < len(self.toks) else None

    def where(self) -> str:
        t = self.peek()
        return f"character {t[2] + 1}" if t else "the end"

    def fail(self, expected: str, got: str | None = None, why: str = "") -> None:
        t = self.peek()
        if t is not None and t[0] == "bad":
            expected, got, why = GRAMMAR, None, ""
        shown = got if got is not None else (repr(t[1]) if t else "the end of the text")
        raise ExprError(f"expected {expected} at {self.where()}; got {shown}" + (f" ({why})" if why else ""))

    def accept(self, *ops: str) -> str | None:
        t = self.peek()
        if t is not None and t[0] == "op" and t[1] in ops:
            self.k += 1
            return t[1]
        return None

    def enter(self) -> None:
        self.depth += 1
        if self.depth > MAX_EXPR_DEPTH:
            self.fail(f"at most {MAX_EXPR_DEPTH} nested parentheses, signs and powers", why="nested too deeply")

    def sized(self, x, start: int):
        if _bits(x) > MAX_EXPR_BITS:
            raise ExprError(f"expected numbers of at most {MAX_EXPR_BITS} bits; the part ending before "
                            f"{self.where()} (from character {start + 1}) is larger")
        return x

    # ---------------------------------------------------------------- grammar
    def parse(self):
        if not self.toks:
            raise ExprError(f"expected an expression ({GRAMMAR}); got an empty text")
        e = self.expr()
        if self.peek() is not None:
            self.fail("an operator (+ - * / ** ^) or the end")
        # sympy folds (x**a)**b and x**a * x**b into one power: bound every power of the result as well
        for node in self.sp.preorder_traversal(e):
            if node.is_Pow and node.exp.is_Integer and abs(int(node.exp)) > MAX_EXPR_EXPONENT:
                raise ExprError(f"expected integer exponents of absolute value at most {MAX_EXPR_EXPONENT}; the "
                                f"expression folds into {_short(self.sp.sstr(node))}")
        if e.has(self.sp.zoo, self.sp.nan, self.sp.oo):
            raise ExprError("expected a finite expression; got one that sympy folds into infinity or nan")
        return e

    def expr(self):
        start = self.peek()[2] if self.peek() else len(self.text)
        e = self.term()
        while (op := self.accept("+", "-")) is not None:
            r = self.term()
            e = self.sized(e + r if op == "+" else e - r, start)
        return e

    def term(self):
        start = self.peek()[2] if self.peek() else len(self.text)
        e = self.unary()
        while (op := self.accept("*", "/")) is not None:
            at = self.where()
            r = self.unary()
            if op == "/":
                if r.is_zero:
                    raise ExprError(f"expected a divisor that is not zero at {at}; got {self.sp.sstr(r)!r}")
                e = e / r
            else:
                e = e * r
            e = self.sized(e, start)
        return e

    def unary(self):
        if (op := self.accept("+", "-")) is not None:
            self.enter()
            e = self.unary()
            self.depth -= 1
            return -e if op == "-" else e
        return self.power()

    def power(self):
        start = self.peek()[2] if self.peek() else len(self.text)
        base = self.atom()
        if self.accept("**", "^") is None:
            return base
        self.enter()
        at = self.where()
        exp = self.unary()
        self.depth -= 1
        sp = self.sp
        limit = f"an integer exponent of absolute value at most {MAX_EXPR_EXPONENT}"
        if not isinstance(exp, sp.Integer) or abs(int(exp)) > MAX_EXPR_EXPONENT:
            why = "not an integer" if not isinstance(exp, sp.Integer) else "an exponent above the limit"
            raise ExprError(f"expected {limit} at {at}; got {_short(sp.sstr(exp))} ({why})")
        n = int(exp)
        if base.is_zero and n < 0:
            raise ExprError(f"expected a non-zero base for the negative exponent at {at}; got 0**{n}")
        if _bits(base) * abs(n) > MAX_EXPR_BITS:  # every number of the base, not only a numeric base
            raise ExprError(f"expected numbers of at most {MAX_EXPR_BITS} bits; the power at {at} (from character "
                            f"{start + 1}) would have about {_bits(base) * abs(n)}")
        if _folded_exponent(base, n) > MAX_EXPR_EXPONENT:  # refused before sympy folds and multiplies it out
            raise ExprError(f"expected integer exponents of absolute value at most {MAX_EXPR_EXPONENT}; the power at "
                            f"{at} (from character {start + 1}) folds into an exponent of "
                            f"{_folded_exponent(base, n)}")
        e = base ** exp
        return self.sized(e, start)

    def atom(self):
        t = self.peek()
        sp = self.sp
        if t is None:
            self.fail("a number, a declared symbol or '('")
        kind, val, pos = t
        if kind == "num":
            self.k += 1
            return self.sized(self.number(val, pos), pos)
        if kind == "name":
            if val not in self.symbols:
                known = ", ".join(sorted(self.symbols)) or "none"
                self.fail("a number, a declared symbol or '('", repr(val), f"not a declared symbol; declared: {known}")
            self.k += 1
            nxt = self.peek()
            if nxt is not None and nxt[0] == "op" and nxt[1] == "(":
                self.fail("an operator (+ - * / ** ^) or the end", why="calls are not part of the grammar")
            sym = self.symbols[val]
            if not isinstance(sym, sp.Basic):
                raise TypeError(f"the symbol {val!r} must be declared as a sympy expression; got {type(sym).__name__}")
            return sym
        if kind == "op" and val == "(":
            self.k += 1
            self.enter()
            e = self.expr()
            self.depth -= 1
            if self.accept(")") is None:
                self.fail("')'")
            return e
        self.fail("a number, a declared symbol or '('")

    def number(self, text: str, pos: int):
        sp = self.sp
        m = re.fullmatch(r"([0-9]*)(?:\.([0-9]*))?(?:[eE]([+-]?[0-9]+))?", text)
        whole, frac, exp = m.group(1), m.group(2) or "", m.group(3)
        e10 = int(exp) if exp is not None and len(exp.lstrip("+-")) <= 6 else None
        if exp is not None and (e10 is None or abs(e10) > MAX_EXPR_DECIMAL_EXPONENT):
            raise ExprError(f"expected a decimal exponent of absolute value at most {MAX_EXPR_DECIMAL_EXPONENT} at "
                            f"character {pos + 1}; got {_short(text)}")
        digits = (whole + frac).lstrip("0") or "0"
        if len(digits) * 3.33 > MAX_EXPR_BITS:
            raise ExprError(f"expected numbers of at most {MAX_EXPR_BITS} bits at character {pos + 1}; got "
                            f"{_short(text)}")
        shift = (e10 or 0) - len(frac)
        v = sp.Integer(int(digits))
        return v * sp.Integer(10) ** shift if shift >= 0 else v / sp.Integer(10) ** (-shift)


def _short(s: str, n: int = 40) -> str:
    return s if len(s) <= n else s[:n] + "..."


def parse_expr(text, symbols: Mapping, where: str = ""):
    """``text`` as an exact sympy expression over ``symbols`` (see the module docstring), never evaluated as Python.

    Parameters
    ----------
    text : str
        The expression, as read from a file.
    symbols : mapping of str to sympy expression
        The names the expression may use and what each stands for (e.g. ``{"tau": Symbol("tau", positive=True)}``).
    where : str
        Names the file and field, e.g. ``"design file 'd.json': T[0][1]"``; prefixed to the message.

    Raises
    ------
    ExprError
        One line: where, what was expected, and what was found.
    """
    pre = f"{where}: " if where else ""
    if not isinstance(text, str):
        raise ExprError(f"{pre}expected an expression string ({GRAMMAR}); got {type(text).__name__}")
    if len(text) > MAX_EXPR_CHARS:
        raise ExprError(f"{pre}expected an expression of at most {MAX_EXPR_CHARS} characters; got {len(text)}")
    try:
        return _Parser(text, symbols).parse()
    except ExprError as exc:
        raise ExprError(f"{pre}{exc}") from None
