"""`tab:param` (Table I): the simulation parameters, checked against the text and the equations they enter.

The printed values are parsed from the LaTeX table of the paper (``ctx.tex``), not retyped.  What is
typed here is only (i) which Params key each table entry is shipped as (:data:`TABLE_KEYS`), (ii) the
physical units of the measurements y~ of eq. (car_model) (:data:`OUTPUT_UNITS`) and (iii) the regular
expressions that find the sentences of the text the table is compared with.

Paper symbols: rho (sliding gain of eq. (SMO); the table calls it M), A_nu (eq. (EOI)), A_f (the
table's A_fil), A_22^s, Delta_bar, eta_bar = [eta~_bar; zeta_2_bar], zeta_1_bar (ass:bound), h the
filter dimension (Sec. II-C) and h_ref the time headway (Sec. II-A; the table's h), r, k_p, k_d.
Car i-1 is car 0 and car i is car 1 of the table.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from decimal import Decimal

import numpy as np
import sympy as sp

from platoon_smo.designer.model import cacc2, cacc2_printed
from platoon_smo.designer.params import SCHEMA

from ._base import Context, Evidence, erratum, num, precondition, record

__all__ = ["LABEL", "STATEMENT", "APPLIED_IN", "ERRATA", "TableEvidence", "derive", "verdict", "check",
           "TableEntry", "parse_table", "parse_unit", "TABLE_KEYS", "OUTPUT_UNITS",
           "shipped_value", "text_facts"]

LABEL = "tab:param"

#: why the claim is checked only for the paper's y~ = [gap, rel_speed, v, a] (verdict "not-applicable" else)
PAPER_MODEL_ONLY = ('Table I gives the parameters of the 4-output model (per-channel vectors of length 4)')

STATEMENT = "Table I lists the parameters used in the simulations of Sec. VI."

#: where the toolkit applies the result: the shipped parameter file (with its departures) and its loader
APPLIED_IN = (("designer/data/table1.toml", "rho"), ("designer/params.py", "load_params"))

#: the errata this claim can report
ERRATA = ("tab:param/A_nu", "tab:param/speed", "tab:param/initial_gap", "tab:param/rho", "tab:param/h_notation",
          "tab:param/r_tau", "tab:param/M_units", "tab:param/gain_units", "eq:car_model/sign")

#: the errata that mean a printed value is wrong for the equation it enters or contradicts the text
WRONG_VALUES = ("tab:param/A_nu", "tab:param/rho", "tab:param/speed")

#: units (exponents of m, s) of the measurements y~ of eq. (car_model), by model output name
OUTPUT_UNITS = {"gap": (1, 0), "rel_speed": (1, -1), "v": (1, -1), "a": (1, -2)}
#: units of the control input u (an acceleration command: da/dt = (u - a) / tau)
U_UNIT = (1, -2)
_M, _S, _ONE = (1, 0), (0, 1), (0, 0)
_INV_S = (0, -1)

#: table entry (LaTeX name, as printed) -> how the shipped Params carries it (our reading):
#: ("scalar", key) | ("initial", key) | ("attack_vec", first_key, per_channel_key) over [u; y2] |
#: ("y1", key) per channel of y1 | ("y2", key) per channel of y2 | ("all", key) per channel of y~
TABLE_KEYS = {
    "p_0(0)": ("initial", "p_prev"), "v_0(0)": ("initial", "v_prev"), "a_0(0)": ("initial", "a_prev"),
    "p_1(0)": ("initial", "p"), "v_1(0)": ("initial", "v"), "a_1(0)": ("initial", "a"),
    r"\tau_0": ("scalar", "tau_prev"), r"\tau_1": ("scalar", "tau"), "L_1": ("scalar", "L"),
    r"r_{\tau}": ("scalar", "r_tau"), "h": ("scalar", "h_ref"), "r": ("scalar", "r"),
    "k_p": ("scalar", "kp"), "k_d": ("scalar", "kd"),
    r"\bar{\Delta}": ("attack_vec", "Delta_u_bar", "Delta_y_bar"),
    r"\bar{\eta}": ("attack_vec", "eta_tilde_bar", "zeta_bar"),
    r"\bar{\zeta}_1": ("y1", "zeta_bar"), r"A_\text{fil}": ("y2", "a_fil"),
    r"A_\nu": ("all", "A_nu"), r"A_{22}^s": ("all", "A22s"), "M": ("all", "rho"),
}

#: how each kind of TABLE_KEYS entry is read (evidence text)
_READING = {"initial": "initial state", "scalar": "scalar", "attack_vec": "[first; per channel of y2 of the chosen "
            "design]", "y1": "per channel of y1 of the chosen design", "y2": "per channel of y2 of the chosen design",
            "all": "per channel of y~ (order of the units printed for M)"}

_NU, _DELTA, _RTAU, _FIL = r"A_\nu", r"\bar{\Delta}", r"r_{\tau}", r"A_\text{fil}"

#: the shipped departures from a printed value, by table entry -> erratum id
DEPARTURES = {r"A_\nu": "tab:param/A_nu"}


@dataclass(frozen=True)
class TableEntry:
    """One parameter of the printed table."""

    name: str  #: LaTeX name as printed, e.g. ``p_1(0)``
    raw: str  #: LaTeX value cell
    kind: str  #: "scalar", "vector", "diag" or "identity"
    values: tuple  #: exact entries (sympy Rationals); identity: the coefficient repeated dim times
    units: tuple  #: LaTeX unit per entry ("" when none printed)
    dims: tuple  #: (m, s) exponents per entry (None when no unit printed)


def _braced(text: str, start: int) -> tuple[str, int]:
    """Content of the brace group opening at text[start] == '{' and the index after it."""
    depth = 0
    for k in range(start, len(text)):
        if text[k] == "{":
            depth += 1
        elif text[k] == "}":
            depth -= 1
            if depth == 0:
                return text[start + 1:k], k + 1
    raise ValueError(f"unbalanced braces at {start}: {text[start:start + 40]!r}")


def _cells(row: str) -> list[str]:
    out = []
    for cell in row.split("&"):
        cell = cell.strip()
        if cell.startswith(r"\multicolumn"):
            k = len(r"\multicolumn")
            for _ in range(2):
                _, k = _braced(cell, cell.index("{", k))
            cell, _ = _braced(cell, cell.index("{", k))
        out.append(cell.strip())
    return out


def parse_unit(u: str):
    """(m, s) exponents of a LaTeX unit: ``m``, ``s^{-1}``, ``\\frac{m}{s^2}``, ``-``; None if not a unit.

    Examples
    --------
    >>> parse_unit(r"\\frac{m}{s^2}"), parse_unit("s^{-1}"), parse_unit("-")
    ((1, -2), (0, -1), (0, 0))
    """
    u = u.strip()
    if u in ("", "-"):
        return _ONE if u == "-" else None
    if u.startswith(r"\frac"):
        a, k = _braced(u, u.index("{"))
        b, k = _braced(u, u.index("{", k))
        if u[k:].strip():
            return None
        da, db = parse_unit(a), parse_unit(b)
        return None if da is None or db is None else (da[0] - db[0], da[1] - db[1])
    m = re.fullmatch(r"([ms])(?:\^\{?(-?\d+)\}?)?", u)
    if not m:
        return None
    e = int(m.group(2) or 1)
    return (e, 0) if m.group(1) == "m" else (0, e)


def _split_unit(x: str) -> tuple[str, str]:
    m = re.search(r"\\left\[(.*)\\right\]\s*$", x) or re.search(r"\[([^\[\]]*)\]\s*$", x)
    if m and x[:m.start()].strip():
        return x[:m.start()].strip(), m.group(1).strip()
    m = re.fullmatch(r"([+-]?\s*\d+(?:\.\d+)?)\s*(\\frac.*)", x)
    if m:
        return m.group(1), m.group(2)
    return x.strip(), ""


def _entry(name: str, cell: str) -> TableEntry:
    x = cell.strip().strip("$").replace(r"\,", " ").strip()
    val, unit = _split_unit(x)
    val = val.strip()
    rat = lambda t: sp.Rational(t.replace(" ", ""))  # noqa: E731  decimal text -> exact
    if m := re.fullmatch(r"\\text\{diag\}\(\[(.*)\]\)", val):
        kind, vals = "diag", tuple(rat(t) for t in m.group(1).split("~") if t.strip())
    elif m := re.fullmatch(r"\[(.*)\]\^\\top", val):
        kind, vals = "vector", tuple(rat(t) for t in m.group(1).split("~") if t.strip())
    elif m := re.fullmatch(r"([+-]?\s*(?:\d+(?:\.\d+)?)?)\s*(?:\\cdot)?\s*I_\{?(\d+)\}?", val):
        c = m.group(1).replace(" ", "")
        coef = sp.Integer(1) if c in ("", "+") else (sp.Integer(-1) if c == "-" else sp.Rational(c))
        kind, vals = "identity", (coef,) * int(m.group(2))
    elif re.fullmatch(r"[+-]?\s*\d+(?:\.\d+)?", val):
        kind, vals = "scalar", (rat(val),)
    else:
        raise ValueError(f"cannot parse the value {cell!r} of {name!r}")
    units = tuple(t.strip() for t in unit.split("~")) if unit else ("",)
    if len(units) == 1 and len(vals) > 1:
        units = units * len(vals)
    if len(units) != len(vals):
        raise ValueError(f"{name!r}: {len(vals)} values but {len(units)} units in {cell!r}")
    return TableEntry(name, cell.strip(), kind, vals, units, tuple(parse_unit(u) for u in units))


def parse_table(tex: str, label: str = LABEL) -> dict[str, TableEntry]:
    """The (parameter, value) pairs of the tabular of the table environment with ``label``.

    Examples
    --------
    >>> t = (r"\\begin{table}\\label{x}\\begin{tabular}{c|c}P & V\\\\\\hline "
    ...      r"$k$ & $2\\,[s^{-1}]$\\\\\\end{tabular}\\end{table}")
    >>> parse_table(t, "x")["k"].values, parse_table(t, "x")["k"].dims
    ((2,), ((0, -1),))
    """
    for env in re.finditer(r"\\begin\{table\}(.*?)\\end\{table\}", tex, re.S):
        if f"\\label{{{label}}}" in env.group(1):
            body = re.search(r"\\begin\{tabular\}\{[^}]*\}(.*?)\\end\{tabular\}", env.group(1), re.S).group(1)
            break
    else:
        raise ValueError(f"no table with \\label{{{label}}}")
    out: dict[str, TableEntry] = {}
    rows = [r.replace(r"\hline", "").strip() for r in re.split(r"\\\\", body)]
    for row in rows[1:]:  # rows[0]: the header "Parameter & Value & ..."
        if not row:
            continue
        cells = _cells(row)
        for k in range(0, len(cells) - 1, 2):
            name = cells[k].strip().strip("$").strip()
            out[name] = _entry(name, cells[k + 1])
    return out


def shipped_value(name: str, ctx: Context) -> tuple:
    """The shipped Params value(s) that stand for table entry ``name`` (exact), in the table's order."""
    how = TABLE_KEYS[name]
    P = ctx.params
    ext = ctx.chosen.ext
    if how[0] == "initial":
        return (sp.Rational(repr(P.initial[how[1]])),)
    if how[0] == "scalar":
        return (P.exact(how[1]),)
    if how[0] == "attack_vec":
        vec = P.exact(how[2])
        return (P.exact(how[1]),) + tuple(vec[j - 1] for j in ext.y2)
    vec = P.exact(how[1])
    if how[0] == "y1":
        return tuple(vec[j - 1] for j in ext.y1)
    if how[0] == "y2":
        return tuple(vec[j - 1] for j in ext.y2)
    return tuple(vec)


def _coverage(ctx: Context) -> dict[str, set]:
    """Params key -> the per-channel indices (or {None} for scalars) some table entry stands for."""
    ext = ctx.chosen.ext
    cov: dict[str, set] = {}
    for how in TABLE_KEYS.values():
        if how[0] in ("initial", "scalar"):
            cov.setdefault(how[1], set()).add(None)
        elif how[0] == "attack_vec":
            cov.setdefault(how[1], set()).add(None)
            cov.setdefault(how[2], set()).update(j - 1 for j in ext.y2)
        elif how[0] in ("y1", "y2"):
            cov.setdefault(how[1], set()).update(j - 1 for j in (ext.y1 if how[0] == "y1" else ext.y2))
        else:
            cov.setdefault(how[1], set()).update(range(ctx.params.p))
    return cov


def _ours(ctx: Context) -> list[str]:
    """Every shipped value that no table entry gives (sorted, deterministic)."""
    cov = _coverage(ctx)
    out = []
    names = ctx.model.outputs
    for table, keys in SCHEMA.items():
        for key, kind in keys.items():
            where = f"[{table}].{key}" if table else key
            if table == "initial":
                if None not in cov.get(key, set()):
                    out.append(where)
                continue
            if kind == "vector":
                for j in range(ctx.params.p):
                    if j not in cov.get(key, set()):
                        out.append(f"{where}[{j}] ({names[j]}) = {getattr(ctx.params, key)[j]!r}")
            elif None not in cov.get(key, set()):
                out.append(f"{where} = {getattr(ctx.params, key)!r}")
    return sorted(out)


def text_facts(tex: str) -> dict:
    """The sentences of the text the table is compared with, found by regular expressions (None: absent)."""
    def find(pat):
        m = re.search(pat, tex, re.S)
        return m
    speed = find(r"constant speed of \$([\d.]+)\s*\\left\[\\frac\{m\}\{s\}\\right\]\\approx\s*(\d+)")
    return {
        "speed_m_s": sp.Rational(speed.group(1)) if speed else None,
        "speed_km_h_approx": sp.Integer(speed.group(2)) if speed else None,
        "A_nu_negative": bool(find(r"A_\\nu\\prec\s*0")),
        "A_f_negative": bool(find(r"A_f\\prec\s*0")),
        "rho_positive": bool(find(r"\\rho\\succ\s*0")),
        "A22s_negative": bool(find(r"A_\{22\}\^s\\prec\s*0")),
        "h_is_filter_dimension": bool(find(r"\$h\$ \(dimension of \$y_\{i,2\}\$\)")),
        "headway_is_h_ref": bool(find(r"h_\\text\{ref\}\$ are the desired standstill distance and time headway")),
        "r_tau_bounds_known": bool(find(r"\$r_\\tau\$ is unknown, but its upper and lower bounds are known")),
        "crash_condition_gap_leq_0": bool(find(r"\\tilde\{y\}_\{i,\(1\)\}\\leq 0")),
        "printed_gap": bool(find(r"p_i-p_\{i-1\}-L_\{i\}")),
        "controller_pd_unscaled": bool(find(r"\\dot\{u\}_i = -\\frac\{1\}\{h_\\text\{ref\}\}u_i\+k_p e_i \+ k_d "
                                            r"\\dot\{e\}_i \+ \\frac\{1\}\{h_\\text\{ref\}\}u_\{i-1\}")),
        "attack_goal_gap_maximal": bool(find(r"\\Delta \\tilde\{y\}_\{\(1\)\} ,\\Delta \\tilde\{y\}_\{\(2\)\}, "
                                             r"\\Delta u& ~~ \\text\{maximal\}")),
        "symbol_M_in_text": bool(re.search(r"\$M\$|\bM\s*=", tex.split(r"\begin{table}")[0])),
    }


def _dims_str(d) -> str:
    """'m s^-2' style text of (m, s) exponents ('1' when dimensionless, 'none' when not printed)."""
    if d is None:
        return "none"
    parts = [b if e == 1 else f"{b}^{e}" for b, e in zip(("m", "s"), d) if e]
    return " ".join(parts) or "1"


def _dec(x) -> str | None:
    """Exact decimal text of a terminating Rational (-309/20 -> '-15.45'), else str(x)."""
    if x is None:
        return None
    x = sp.sympify(x)
    if isinstance(x, sp.Rational):
        q = int(x.q)
        k = 0
        while q % 2 == 0 or q % 5 == 0:
            q //= 2 if q % 2 == 0 else 5
            k += 1
        if q == 1:
            txt = str(Decimal(int(x.p)) / Decimal(int(x.q)))
            return txt
    return str(x)


def _decs(xs) -> list[str]:
    return [_dec(x) for x in xs]


def _expected_dims(ctx: Context) -> dict[str, tuple]:
    """Units each table entry must have, from the equations it enters (m, s exponents per entry)."""
    out_u = [OUTPUT_UNITS[o] for o in ctx.model.outputs]
    ext = ctx.chosen.ext
    sub = lambda a, b: (a[0] - b[0], a[1] - b[1])  # noqa: E731  a / b
    du = sub(U_UNIT, _S)  # du/dt of the controller
    e_unit, de_unit = OUTPUT_UNITS["gap"], sub(OUTPUT_UNITS["gap"], _S)  # e = y~(1) - (r + h_ref y~(3))
    y2u = tuple(out_u[j - 1] for j in ext.y2)
    return {
        "p_0(0)": (_M,), "p_1(0)": (_M,), "v_0(0)": (sub(_M, _S),), "v_1(0)": (sub(_M, _S),),
        "a_0(0)": (U_UNIT,), "a_1(0)": (U_UNIT,), r"\tau_0": (_S,), r"\tau_1": (_S,), "L_1": (_M,),
        r"r_{\tau}": (_ONE,), "h": (_S,), "r": (_M,),
        "k_p": (sub(du, e_unit),), "k_d": (sub(du, de_unit),),  # printed controller of Sec. II-A
        r"\bar{\Delta}": (U_UNIT,) + y2u, r"\bar{\eta}": (U_UNIT,) + y2u,  # eta~ = (r_tau - 1)(u - a)
        r"\bar{\zeta}_1": tuple(out_u[j - 1] for j in ext.y1),
        r"A_\text{fil}": (_INV_S,) * ext.h, r"A_\nu": (_INV_S,) * ctx.params.p,
        r"A_{22}^s": (_INV_S,) * ctx.params.p,
        "M": tuple(sub(u, _S) for u in out_u),  # rho enters de2/dt: units of y per second (y~ order)
    }


#: the sign conditions on the table's gains: key of evidence.signs -> in words
SIGNS = {"A_nu_negative": "A_nu < 0 (eq. (EOI))", "A_fil_negative": "A_fil < 0 (A_f of Sec. II-C)",
         "A22s_negative": "A_22^s < 0 (eq. (SMO))", "rho_positive": "rho = M > 0 (eq. (SMO))",
         "physical_constants_positive": "positive physical constants"}

#: the dimension conditions: key of evidence.dimensions -> in words
DIMENSIONS = {"Delta_bar_has_1_plus_h": "Delta_bar has 1 + h entries",
              "eta_bar_has_1_plus_h": "eta_bar has 1 + h entries",
              "zeta_1_bar_has_p_minus_h": "zeta_1_bar has p - h entries",
              "A_nu_A22s_M_have_p": "A_nu, A_22^s, M have p entries"}


@dataclass(frozen=True, repr=False)
class TableEvidence(Evidence):
    """What `tab:param`'s verdict and text are computed from (the table parsed from the paper's LaTeX)."""

    NOTES = {**{f"signs.{k}": v for k, v in SIGNS.items()}, **{f"dimensions.{k}": v for k, v in DIMENSIONS.items()},
             "EOI_filter.nu_fil_10s_printed_A_nu": "nu_fil(10 s) with the printed A_nu",
             "EOI_filter.nu_fil_10s_shipped_A_nu": "nu_fil(10 s) with the shipped A_nu",
             "r_tau.bounds_required": "bounds on r_tau required by ass:sys_uncertainty",
             "r_tau.max_abs_u_minus_a_m_s2": "max |u - a| [m/s^2] that eta_tilde_bar implies"}
    DATA_MAPS = ("printed_vs_shipped", "our_reading_of_the_table", "units")

    tab: dict  #: parse_table(tex): entry name -> TableEntry
    facts: dict  #: text_facts(tex)
    comparison: dict  #: entry -> {"printed", "shipped", "params_key", "status"}
    unexplained: list  #: entries that differ without an erratum, or have no Params key
    missing_keys: list  #: TABLE_KEYS entries absent from the table
    x0: dict  #: the table's initial state
    sens: dict  #: model name -> (d y~(1) / d p_(i-1), d y~(2) / d v_(i-1))
    gap0: sp.Expr  #: initial gap, our sign
    gap0_printed: sp.Expr  #: initial gap, printed sign
    v_text: sp.Expr | None  #: the text's constant speed
    filter: dict  #: the EOI filter from 0 under nu = 1: "solution", "ode_ok", "printed", "shipped" (at 10 s)
    F2D: np.ndarray  #: |F2| Delta_bar (y order)
    rho_tab_y: np.ndarray  #: M in y order
    admissible: list  #: largest admissible Delta_bar per channel ("any", "none" or a number)
    units: dict  #: entry -> {"printed", "printed_dims", "required_dims", "consistent"}
    unit_bad: list  #: entries with inconsistent units
    ours: list  #: shipped values no table entry gives
    shipped: dict  #: {"A_nu", "r_tau_bounds"} as shipped
    design: dict  #: {"h", "p", "order"} of the chosen design
    rho: np.ndarray  #: shipped rho (y order)
    tc: object  #: ThresholdConstants (rho conditions)

    def v(self, name: str, k: int = 0):
        """Entry ``k`` of table entry ``name`` (exact)."""
        return self.tab[name].values[k]

    @property
    def a_nu_ok(self) -> bool:
        """Every printed A_nu entry is negative."""
        return all(x < 0 for x in self.tab[_NU].values)

    @property
    def v_tab(self):
        """The table's speed v_1(0)."""
        return self.v("v_1(0)")

    @property
    def gap_eq_table(self):
        """r + h_ref v at the table's speed."""
        return self.v("r") + self.v("h") * self.v_tab

    @property
    def gap_eq_text(self):
        """r + h_ref v at the text's speed (None without it)."""
        return None if self.v_text is None else self.v("r") + self.v("h") * self.v_text

    @property
    def e0(self):
        """Ploeg controller error e = y~(1) - (r + h_ref y~(3)) at t = 0."""
        return self.gap0 - self.gap_eq_table

    @property
    def du0(self):
        """du/dt(0) with u = u_prev = a = 0 and de/dt = y~(2) - h_ref a = 0."""
        return self.v("k_p") * self.e0

    def signs(self) -> dict:
        """SIGNS key -> the sign condition, printed values and whether it holds."""
        tab, facts, v = self.tab, self.facts, self.v
        return {
            "A_nu_negative": {"required_in_text": facts["A_nu_negative"], "printed": _decs(tab[_NU].values),
                              "holds": self.a_nu_ok},
            "A_fil_negative": {"required_in_text": facts["A_f_negative"], "printed": _decs(tab[_FIL].values),
                               "holds": all(x < 0 for x in tab[_FIL].values),
                               "dimension": len(tab[_FIL].values), "h_of_chosen_design": self.design["h"]},
            "A22s_negative": {"required_in_text": facts["A22s_negative"], "printed": _decs(tab[r"A_{22}^s"].values),
                              "holds": all(x < 0 for x in tab[r"A_{22}^s"].values)},
            "rho_positive": {"required_in_text": facts["rho_positive"], "printed": _decs(tab["M"].values),
                             "holds": all(x > 0 for x in tab["M"].values)},
            "physical_constants_positive": {"holds": all(v(k) > 0 for k in (r"\tau_0", r"\tau_1", "L_1", _RTAU,
                                                                           "h", "r", "k_p", "k_d"))},
        }

    def dimensions(self) -> dict:
        """DIMENSIONS key -> whether the entry has the length its equation needs."""
        tab, h, p = self.tab, self.design["h"], self.design["p"]
        return {"Delta_bar_has_1_plus_h": len(tab[_DELTA].values) == 1 + h,
                "eta_bar_has_1_plus_h": len(tab[r"\bar{\eta}"].values) == 1 + h,
                "zeta_1_bar_has_p_minus_h": len(tab[r"\bar{\zeta}_1"].values) == p - h,
                "A_nu_A22s_M_have_p": all(len(tab[k].values) == p for k in (_NU, r"A_{22}^s", "M"))}

    def to_json(self) -> dict:
        facts, v, tc, f = self.facts, self.v, self.tc, self.filter
        kmh = _kmh
        return self.with_notes({
            "printed_vs_shipped": self.comparison,
            "unexplained_differences": self.unexplained,
            "ours_not_in_table": self.ours,
            "our_reading_of_the_table": {name: _READING[TABLE_KEYS[name][0]] + " -> " + ".".join(TABLE_KEYS[name][1:])
                                         for name in sorted(TABLE_KEYS)},
            "speed": {"text_m_s": _dec(self.v_text), "text_km_h_approx": _dec(facts["speed_km_h_approx"]),
                      "table_v0_v1_m_s": [_dec(v("v_0(0)")), _dec(self.v_tab)],
                      "km_h_of_text_speed": _dec(kmh(self.v_text)) if self.v_text is not None else None,
                      "km_h_of_table_speed": _dec(kmh(self.v_tab))},
            "initial_gap": {"gap0_our_sign_m": _dec(self.gap0), "gap0_printed_sign_m": _dec(self.gap0_printed),
                            "equilibrium_r_plus_h_v_table_speed_m": _dec(self.gap_eq_table),
                            "equilibrium_r_plus_h_v_text_speed_m": _dec(self.gap_eq_text),
                            "offset_from_equilibrium_table_speed_m": _dec(self.e0),
                            "du_dt_at_t0_m_s3": _dec(self.du0),
                            "gap0_equals_equilibrium_at_text_speed": self.gap_eq_text == self.gap0},
            "car_model_sign": {"printed_gap_formula_in_text": facts["printed_gap"],
                               "crash_condition_in_text_y1_leq_0": facts["crash_condition_gap_leq_0"],
                               "printed_gap_at_t0_m": _dec(self.gap0_printed), "crashed_at_t0_with_printed_sign":
                                   bool(self.gap0_printed <= 0), "our_gap_at_t0_m": _dec(self.gap0),
                               "attack_goal_in_text_maximal_Delta_y1_Delta_y2": facts["attack_goal_gap_maximal"],
                               "d_y1_d_p_prev_ours_printed": [_dec(self.sens["cacc2"][0]),
                                                              _dec(self.sens["cacc2_printed"][0])],
                               "d_y2_d_v_prev_ours_printed": [_dec(self.sens["cacc2"][1]),
                                                              _dec(self.sens["cacc2_printed"][1])]},
            "signs": self.signs(), "dimensions": self.dimensions(),
            "EOI_filter": {"solution": f"nu_fil(t) = {f['solution']} (nu_fil(0) = 0, nu = 1; checked by "
                                       f"substitution: {f['ode_ok']})",
                           "nu_fil_10s_printed_A_nu": _dec(f["printed"]), "as_float": num(float(f["printed"])),
                           "nu_fil_10s_shipped_A_nu": num(float(f["shipped"]), 12)},
            "rho_condition": {"F2_abs_Delta_bar": num(self.F2D), "rho_table_in_y_order": num(self.rho_tab_y),
                              "with_attack": tc.rho_condition, "healthy": tc.rho_condition_healthy,
                              "horizon_s": tc.horizon,
                              "F2_Delta_bar_alone_exceeds_every_M_entry_on": self.exceeds_every_M(),
                              "largest_admissible_Delta_bar_per_channel": self.admissible},
            "units": self.units, "units_inconsistent": self.unit_bad,
            "notation": {"h_in_table": self.tab["h"].raw,
                         "h_is_filter_dimension_in_text": facts["h_is_filter_dimension"],
                         "headway_is_h_ref_in_text": facts["headway_is_h_ref"],
                         "filter_dimension_chosen": self.design["h"], "M_defined_in_text": facts["symbol_M_in_text"]},
            "r_tau": {"printed": self.tab[_RTAU].raw, "bounds_required": facts["r_tau_bounds_known"],
                      "bounds_in_table": False, "shipped_bounds": list(self.shipped["r_tau_bounds"]),
                      "max_abs_u_minus_a_m_s2": _dec(v(r"\bar{\eta}") / abs(v(_RTAU) - 1))},
        })

    def exceeds_every_M(self) -> list[int]:
        """Channels (y order) where |F2| Delta_bar alone exceeds every entry of M."""
        return [int(k) for k in range(self.design["p"]) if self.F2D[k] > float(max(self.tab["M"].values))]


def _kmh(x):
    """m/s -> km/h, exact."""
    return x * sp.Rational(18, 5)


def _comparison(tab: dict, ctx: Context) -> tuple[dict, list]:
    """(a) printed vs shipped: entry -> record, and the entries that differ without an erratum."""
    comparison, unexplained = {}, []
    for name in sorted(tab):
        if name not in TABLE_KEYS:
            unexplained.append(f"{name} (no Params key)")
            continue
        shipped = shipped_value(name, ctx)
        same = tuple(shipped) == tuple(tab[name].values)
        status = "same" if same else DEPARTURES.get(name, "differs without erratum")
        if status == "differs without erratum":
            unexplained.append(name)
        comparison[name] = {"printed": _decs(tab[name].values), "shipped": _decs(shipped),
                            "params_key": ".".join(TABLE_KEYS[name][1:]), "status": status}
    return comparison, unexplained


def _initial_outputs(tab: dict) -> tuple[dict, dict, dict]:
    """The table's initial state, the initial outputs and the sensitivities of gap and rel_speed, both sign
    conventions of eq. (car_model)."""
    v = lambda name: tab[name].values[0]  # noqa: E731
    x0 = {"p_prev": v("p_0(0)"), "v_prev": v("v_0(0)"), "a_prev": v("a_0(0)"),
          "p": v("p_1(0)"), "v": v("v_1(0)"), "a": v("a_1(0)")}
    out0, sens = {}, {}
    for model in (cacc2(), cacc2_printed()):
        x = sp.Matrix([x0[st] for st in model.states])
        y = (model.C * x + model.c).xreplace({sym: v("L_1") for sym in model.c.free_symbols})
        out0[model.name] = dict(zip(model.outputs, y))
        # "car i-1 further away / moving away" = p_(i-1) resp. v_(i-1) larger: sign of the output's sensitivity
        sens[model.name] = (model.C[model.outputs.index("gap"), model.states.index("p_prev")],
                            model.C[model.outputs.index("rel_speed"), model.states.index("v_prev")])
    return x0, out0, sens


def _eoi_filter(tab: dict, ctx: Context) -> dict:
    """(b) dnu_fil/dt = a (nu_fil - nu) from 0 under nu = 1, solved and checked; its value at 10 s."""
    a_sym, t_sym, n0, nu = sp.Symbol("a"), sp.Symbol("t", nonnegative=True), sp.Integer(0), sp.Integer(1)
    sol = sp.exp(a_sym * t_sym) * n0 + (1 - sp.exp(a_sym * t_sym)) * nu
    return {"solution": sol, "ode_ok": sp.simplify(sp.diff(sol, t_sym) - a_sym * (sol - nu)) == 0,
            "printed": sol.subs({a_sym: tab[_NU].values[0], t_sym: 10}),
            "shipped": sol.subs({a_sym: sp.Rational(repr(ctx.params.A_nu[0])), t_sym: 10})}


def _units(tab: dict, ctx: Context) -> tuple[dict, list]:
    """(e) the printed units against the ones the equations require."""
    expected = _expected_dims(ctx)
    units, unit_bad = {}, []
    for name in sorted(tab):
        if name not in expected:
            continue
        got, want = tab[name].dims, expected[name]
        ok = tuple(got) == tuple(want)
        units[name] = {"printed": list(tab[name].units), "printed_dims": [_dims_str(d) for d in got],
                       "required_dims": [_dims_str(d) for d in want], "consistent": ok}
        if not ok:
            unit_bad.append(name)
    return units, unit_bad


def derive(ctx: Context) -> TableEvidence:
    """Parse Table I from ``ctx.tex`` and compute every fact its verdict and errata rest on."""
    tab = parse_table(ctx.tex)
    nd, tc = ctx.nd, ctx.tc
    comparison, unexplained = _comparison(tab, ctx)
    x0, out0, sens = _initial_outputs(tab)
    facts = text_facts(ctx.tex)
    # (c) the rho condition
    F2 = np.array(sp.Matrix(nd.transformed.F2).xreplace(ctx.vals).evalf(), dtype=float)
    F2D = np.abs(F2) @ np.array([float(x) for x in tab[_DELTA].values])
    healthy = np.array(tc.rho_condition_healthy["margin"])
    with np.errstate(divide="ignore", invalid="ignore"):
        admissible = np.where(F2D > 0, healthy / np.where(F2D > 0, F2D, 1.0), np.inf)
    units, unit_bad = _units(tab, ctx)
    return TableEvidence(
        tab=tab, facts=facts, comparison=comparison, unexplained=unexplained,
        missing_keys=sorted(set(TABLE_KEYS) - set(tab)), x0=x0, sens=sens, gap0=out0["cacc2"]["gap"],
        gap0_printed=out0["cacc2_printed"]["gap"], v_text=facts["speed_m_s"], filter=_eoi_filter(tab, ctx),
        F2D=F2D, rho_tab_y=np.array([float(tab["M"].values[j - 1]) for j in nd.order]),  # M in y~ order -> y order
        # per channel: no attack term ("any"), healthy condition already violated ("none"), else the bound
        admissible=["any" if not np.isfinite(x) else ("none" if x <= 0 else num(x, 6)) for x in admissible],
        units=units, unit_bad=unit_bad, ours=_ours(ctx),
        shipped={"A_nu": list(ctx.params.A_nu), "r_tau_bounds": ctx.params.r_tau_bounds},
        design={"h": nd.h, "p": nd.p, "order": list(nd.order)}, rho=nd.rho, tc=tc)


def preconditions(ev: TableEvidence) -> list[dict]:
    """The table parsed, A_nu's sign and the rho condition."""
    tc = ev.tc
    return [
        precondition("table_parsed", "Table I parsed from the paper's LaTeX", not ev.missing_keys,
                     f"{len(ev.tab)} entries; table entries without a Params key: {ev.unexplained or 'none'}; "
                     f"expected but absent: {ev.missing_keys or 'none'}"),
        precondition("A_nu_negative", "A_nu < 0 as eq. (EOI) requires", ev.a_nu_ok,
                     f"printed A_nu = {ev.tab[_NU].raw}"),
        precondition("rho_condition", "rho condition of prop:err_bounds with |F2| Delta_bar", tc.rho_condition["holds"],
                     f"rho = {num(ev.rho)} vs rhs {tc.rho_condition['rhs']} (y order {ev.design['order']})"),
    ]


def errata(ev: TableEvidence) -> list[dict]:
    """Every printed value, unit or notation of Table I that is wrong or needs a reading."""
    return _value_errata(ev) + _reading_errata(ev)


def _value_errata(ev: TableEvidence) -> list[dict]:
    """The printed values that are wrong for the equation they enter or contradict the text."""
    tab, facts, v, tc, out = ev.tab, ev.facts, ev.v, ev.tc, []
    gap0, v_tab, v_text = ev.gap0, ev.v_tab, ev.v_text
    L, order = v("L_1"), ev.design["order"]
    if not ev.a_nu_ok:
        fp = ev.filter["printed"]
        out.append(erratum(
            "tab:param/A_nu", "Table I, A_nu", f"A_nu = {tab[_NU].raw}",
            f"A_nu < 0 (eq. (EOI)); we ship A_nu = diag({ev.shipped['A_nu']})",
            f"eq. (EOI) requires A_nu < 0 (stated in the text: {facts['A_nu_negative']}); with the printed "
            f"A_nu the filter dnu_fil/dt = A_nu (nu_fil - nu) is unstable: from 0 under nu = 1, nu_fil(10 s) = "
            f"{sp.simplify(fp)} = {num(float(fp), 6)}"))
    if v_text is not None and v_text != v_tab:
        out.append(erratum(
            "tab:param/speed", "Sec. VI-A text vs Table I, v_0(0), v_1(0)",
            f"text: constant speed {_dec(v_text)} m/s (~{facts['speed_km_h_approx']} km/h); table: {_dec(v_tab)} m/s",
            f"one speed; {_dec(v_text)} m/s makes the table's initial positions an equilibrium "
            "(see tab:param/initial_gap)"
            if ev.gap_eq_text == gap0 else "one speed",
            f"{_dec(v_text)} m/s = {_dec(_kmh(v_text))} km/h, {_dec(v_tab)} m/s = {_dec(_kmh(v_tab))} km/h; initial "
            f"gap p_0(0) - p_1(0) - L_1 = {_dec(gap0)} m; r + h_ref v = {_dec(ev.gap_eq_text)} m at the text's "
            f"speed, {_dec(ev.gap_eq_table)} m at the table's"))
    if ev.e0 != 0:
        out.append(erratum(
            "tab:param/initial_gap", "Table I, p_1(0) with v_0(0) = v_1(0)",
            f"p_0(0) = {_dec(v('p_0(0)'))} m, p_1(0) = {_dec(v('p_1(0)'))} m, L_1 = {_dec(L)} m, v = {_dec(v_tab)} m/s",
            f"a constant-speed start needs gap = r + h_ref v: p_1(0) = {_dec(ev.x0['p_prev'] - L - ev.gap_eq_table)} "
            f"m at {_dec(v_tab)} m/s (or v = {_dec(v_text)} m/s with the printed positions)",
            f"gap(0) = {_dec(gap0)} m vs r + h_ref v = {_dec(ev.gap_eq_table)} m: controller error e(0) = "
            f"{_dec(ev.e0)} m, du/dt(0) = k_p e(0) = {_dec(ev.du0)} m/s^3 != 0 (the platoon starts off equilibrium)"))
    if not tc.rho_condition["holds"]:
        out.append(erratum(
            "tab:param/rho", "Table I, M (= rho) with Delta_bar",
            f"M = {tab['M'].raw}, Delta_bar = {tab[_DELTA].raw}",
            "rho > |A21| e1_tilde + |A22 D| zeta1_bar + |E2| eta_bar + |F2| Delta_bar (prop:err_bounds, "
            f"lem:attack_est, thm:attack_est): per channel (y order {order}) rho > {tc.rho_condition['rhs']}",
            f"|F2| Delta_bar = {num(ev.F2D)} alone exceeds every entry of M (max {_dec(max(tab['M'].values))}); "
            f"margins {tc.rho_condition['margin']} at horizon {tc.horizon} s; with the printed M the healthy margins "
            f"allow Delta_bar <= {ev.admissible} per channel"))
    return out


def _reading_errata(ev: TableEvidence) -> list[dict]:
    """Notation, units and missing values: the table is usable only with the readings stated here."""
    tab, facts, v, out = ev.tab, ev.facts, ev.v, []
    gap0, gap0_printed, sens = ev.gap0, ev.gap0_printed, ev.sens
    if facts["h_is_filter_dimension"] and facts["headway_is_h_ref"] and tab["h"].dims[0] == _S:
        out.append(erratum(
            "tab:param/h_notation", "Table I, h", f"h = {tab['h'].raw}",
            f"h_ref = {_dec(v('h'))} s (time headway of Sec. II-A); h is the filter dimension (h = {ev.design['h']} "
            "in the chosen design)",
            "Sec. II-C defines h as the dimension of y_{i,2}; the controller of Sec. II-A writes the headway h_ref"))
    if facts["r_tau_bounds_known"]:
        out.append(erratum(
            "tab:param/r_tau", "Table I, r_tau", f"r_tau = {tab[_RTAU].raw} only",
            f"the bounds on r_tau that ass:sys_uncertainty assumes known; we ship {list(ev.shipped['r_tau_bounds'])} "
            "(ours)",
            "ass:sys_uncertainty: r_tau unknown, upper and lower bounds known; the table gives the true value only"))
    units = ev.units
    if "M" in ev.unit_bad:
        out.append(erratum(
            "tab:param/M_units", "Table I, M",
            f"M = {tab['M'].raw} (M is not defined in the text)",
            f"rho of eq. (SMO), units of y per second: {units['M']['required_dims']} (y~ order)",
            f"nu = -rho sgn(e_y) enters de2/dt (eq. (SMO_err_dyn)); printed units {units['M']['printed_dims']}"))
    if "k_p" in ev.unit_bad or "k_d" in ev.unit_bad:
        out.append(erratum(
            "tab:param/gain_units", "Table I, k_p and k_d vs the controller of Sec. II-A",
            f"k_p = {tab['k_p'].raw}, k_d = {tab['k_d'].raw} with du/dt = -u/h_ref + k_p e + k_d de/dt + "
            f"u_(i-1)/h_ref",
            f"in the printed controller k_p has units {units['k_p']['required_dims'][0]} and k_d "
            f"{units['k_d']['required_dims'][0]}; the printed units fit a PD term scaled by 1/h_ref",
            f"[du/dt] = m s^-3, [e] = m, [de/dt] = m s^-1 (controller text printed as assumed: "
            f"{facts['controller_pd_unscaled']}); we simulate the printed equation with the printed numbers"))
    if gap0_printed <= 0 and facts["printed_gap"] and sens["cacc2_printed"][0] < 0:
        out.append(erratum(
            "eq:car_model/sign", "eq. (car_model), outputs y~(1), y~(2)",
            "y~(1) = p_i - p_(i-1) - L_i, y~(2) = v_i - v_(i-1)",
            "y~(1) = p_(i-1) - p_i - L_i (gap), y~(2) = v_(i-1) - v_i (its derivative)",
            f"with Table I's initial positions the printed y~(1)(0) = {_dec(gap0_printed)} m <= 0, the paper's own "
            f"crash condition (Sec. VI-B, y~_(i,(1)) <= 0); ours gives {_dec(gap0)} m; the controller's equilibrium "
            f"needs y~(1) = r + h_ref v > 0, and eq. (attack_goal) ('maximal' Delta y~(1), Delta y~(2) signal car "
            f"i-1 further away or moving away) needs dy~(1)/dp_(i-1) > 0, dy~(2)/dv_(i-1) > 0: printed "
            f"{_dec(sens['cacc2_printed'][0])}, {_dec(sens['cacc2_printed'][1])}, ours {_dec(sens['cacc2'][0])}, "
            f"{_dec(sens['cacc2'][1])}"))
    return out


def verdict(ev: TableEvidence) -> str:
    """'fails': a printed value is wrong for the equation it enters or contradicts the text (WRONG_VALUES);
    notation, units and missing values alone make the table usable only with the readings we state."""
    ids = {e["id"] for e in errata(ev)}
    if ids & set(WRONG_VALUES):
        return "fails"
    return "holds-with-conditions" if ids else "holds"


def summary(ev: TableEvidence) -> str:
    """The departures, each erratum in a phrase, and the count of our own values."""
    departed = sorted(k for k, c in ev.comparison.items() if c["status"] != "same")
    phrases = {
        "tab:param/A_nu": f"A_nu printed {_decs(ev.tab[_NU].values)} must be < 0 for a stable EOI filter",
        "tab:param/speed": f"speed {_dec(ev.v_tab)} m/s in the table vs {_dec(ev.v_text)} m/s in the text",
        "tab:param/initial_gap": f"initial gap {_dec(ev.gap0)} m vs r + h_ref v = {_dec(ev.gap_eq_table)} m "
                                 f"({_dec(ev.gap_eq_text)} m at the text's speed)",
        "tab:param/rho": f"|F2| Delta_bar = {num(ev.F2D)} exceeds rho (M) on channels "
                         f"{[int(k) for k in range(ev.design['p']) if ev.F2D[k] > ev.rho_tab_y[k]]} (y order)",
        "tab:param/h_notation": "h (headway) clashes with h (filter dimension)",
        "tab:param/r_tau": "r_tau bounds missing",
        "tab:param/M_units": "M is rho; its units miss 1/s",
        "tab:param/gain_units": "k_p, k_d units do not fit the printed controller",
        "eq:car_model/sign": f"the printed gap sign gives y~(1)(0) = {_dec(ev.gap0_printed)} m",
    }
    return (f"Parsed {len(ev.tab)} entries of Table I from the paper's LaTeX. The shipped table1.toml differs from "
            f"the printed values in {departed or 'none'}"
            + (f" and without an erratum in {ev.unexplained}" if ev.unexplained else "") + ". "
            + "; ".join(f"{phrases.get(e['id'], e['id'])} ({e['id']})" for e in errata(ev))
            + f". {len(ev.ours)} shipped values are ours (not in the table).")


def headline(ev: TableEvidence) -> str:
    """The verdict in one line (the verdict table of claims.md)."""
    ids = [e["id"] for e in errata(ev)]
    wrong = [i.split("/")[-1] for i in ids if i in WRONG_VALUES]
    if wrong:
        return (f"{len(wrong)} printed values are wrong ({', '.join(wrong)}); {len(ids) - len(wrong)} more errata "
                f"in notation and units; {len(ev.ours)} shipped values are ours.")
    return f"{len(ids)} errata in notation and units; {len(ev.ours)} shipped values are ours."


def corrected(ev: TableEvidence) -> dict:
    """The shipped table1.toml: the printed values with the errata applied."""
    return {"holds": not ev.unexplained,
            "form": "table1.toml: the printed values with the errata applied (A_nu < 0, our rho) and our values "
                    "where the table has none"}


def check(ctx: Context):
    """The claim record of `tab:param` and its errata: :func:`derive`, then everything else from the evidence."""
    return record(ctx, sys.modules[__name__])
