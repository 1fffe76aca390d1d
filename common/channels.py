"""Names of the detector's signals: one scheme for the C API documentation, the CSV columns, the JSON and the figures.

The scheme (also the table "Channel names" of codegen/c/README.md):

* a **measurement** of y~ is named by the model's output: ``gap``, ``rel_speed``, ``v``, ``a``;
* a **channel** of the extended output y = [y1; z] (the order of ``nu_fil``, thresholds, ``alarm_mask`` bits)
  is named by the measurement it comes from, ``z_`` in front for a filtered one: ``rel_speed``, ``z_gap``, ...;
* an **attack** Delta = [Delta u; Delta y2] is ``Delta_u`` and ``Delta_<measurement>`` (estimates likewise);
* indices, where an array needs them, count from **0** (C order) in every document; the paper's 1-based
  y~(j) appears only next to a name, as "y~(j)" in the paper's notation;
* a **CSV column** is ``<quantity>_<name>`` (:func:`csv_column`): ``attack_gap``, ``nu_fil_z_gap``,
  ``threshold_rel_speed``, ``estimate_Delta_u``, ...; never a number in place of the name.  Its description
  (with the unit) is :func:`describe_column`.

:func:`channel_names`, :func:`delta_names`, :func:`csv_column` and :func:`math_label` are the one
implementation; everything that names a channel calls them.  :func:`paper_channel_names` is the paper's numbered
notation (``y~(2)``, ``z_1``), kept where design_space.json has always used it (the general family's K columns).
"""

from __future__ import annotations

from .errors import ParameterError

__all__ = ["channel_names", "paper_channel_names", "delta_names", "math_label", "unit", "injection_unit", "csv_column",
           "describe_column", "UNITS", "MATH", "CSV_QUANTITIES"]

#: unit of each measurement and input (plain text; figures use :func:`unit` with ``math=True``)
UNITS = {"gap": "m", "rel_speed": "m/s", "v": "m/s", "a": "m/s^2", "u": "m/s^2", "u_prev": "m/s^2"}
#: mathtext of each measurement and input (the paper's symbols: car i follows car i-1)
MATH = {"gap": r"d_i", "rel_speed": r"v_{i-1} - v_i", "v": r"v_i", "a": r"a_i", "u": r"u_i",
        "u_prev": r"u_{i-1}"}


def channel_names(outputs, y1, y2) -> list[str]:
    """Names of the channels of y = [y1; z], in that order (``y1``, ``y2``: 1-based indices into ``outputs``).

    >>> channel_names(["gap", "rel_speed", "v", "a"], [2], [1, 3, 4])
    ['rel_speed', 'z_gap', 'z_v', 'z_a']
    """
    outs = list(outputs)
    return [outs[j - 1] for j in y1] + ["z_" + outs[j - 1] for j in y2]


def paper_channel_names(y1, y2) -> list[str]:
    """The channels of y = [y1; z] in the paper's numbered notation: ``y~(j)`` for y1, ``z_j`` for y2 (1-based j).

    >>> paper_channel_names([2], [1, 3, 4])
    ['y~(2)', 'z_1', 'z_3', 'z_4']
    """
    return [f"y~({j})" for j in y1] + [f"z_{j}" for j in y2]


def delta_names(outputs, y2) -> list[str]:
    """Names of the entries of Delta = [Delta u; Delta y2] (and of the estimates).

    >>> delta_names(["gap", "rel_speed", "v", "a"], [1, 3, 4])
    ['Delta_u', 'Delta_gap', 'Delta_v', 'Delta_a']
    """
    outs = list(outputs)
    return ["Delta_u"] + ["Delta_" + outs[j - 1] for j in y2]


def unit(name: str, math: bool = False) -> str:
    """Unit of a measurement, channel (``z_`` stripped) or attack (``Delta_`` stripped); '1' when unknown.

    >>> unit("z_a"), unit("Delta_u", math=True), unit("rel_speed")
    ('m/s^2', 'm/s$^2$', 'm/s')
    """
    base = name.removeprefix("Delta_").removeprefix("z_")
    u = UNITS.get(base, "1")
    return u.replace("^2", "$^2$") if math else u


def injection_unit(name: str, math: bool = False) -> str:
    """Unit of the output injection nu (and of nu_fil, the thresholds, rho) on a channel: the channel's unit
    per second, since nu enters de_y/dt (erratum ``tab:param/M_units``).

    >>> injection_unit("z_gap"), injection_unit("rel_speed"), injection_unit("z_a", math=True)
    ('m/s', 'm/s^2', 'm/s$^3$')
    """
    u = {"m": "m/s", "m/s": "m/s^2", "m/s^2": "m/s^3"}.get(unit(name), unit(name) + "/s")
    return u.replace("^2", "$^2$").replace("^3", "$^3$") if math else u


def math_label(name: str) -> str:
    """Mathtext of a measurement, channel or attack name, for figure labels.

    >>> math_label("rel_speed"), math_label("z_gap"), math_label("Delta_u")
    ('$v_{i-1} - v_i$', '$z(d_i)$', '$\\\\Delta u$')
    """
    if name == "Delta_u":  # the attack on the received input u_{i-1} (the paper's Delta u)
        return "$\\Delta u$"
    if name.startswith("Delta_"):
        base = name[len("Delta_"):]
        return "$\\Delta " + MATH.get(base, r"\mathrm{" + base.replace("_", r"\_") + "}") + "$"
    if name.startswith("z_"):
        base = name[2:]
        return "$z(" + MATH.get(base, r"\mathrm{" + base.replace("_", r"\_") + "}") + ")$"
    return "$" + MATH.get(name, r"\mathrm{" + name.replace("_", r"\_") + "}") + "$"


#: the per-signal quantities of the CSV files: quantity -> (what it is, "signal" or "injection": the unit of
#: the name itself (:func:`unit`) or of the output injection on it (:func:`injection_unit`))
CSV_QUANTITIES = {
    "attack": ("injected attack on", "signal"),
    "nu_fil": ("EOI nu_fil (filtered output injection, eq. (EOI)) on channel", "injection"),
    "nu_eq": ("equivalent output injection nu_eq on channel", "injection"),
    "threshold": ("upper threshold of nu_fil (thm:threshold) on channel", "injection"),
    "threshold_lo": ("lower threshold of nu_fil (thm:threshold, mirrored) on channel", "injection"),
    "estimate": ("attack estimate Delta_hat = -G^+ nu_fil (thm:attack_est) of", "signal"),
}


def csv_column(quantity: str, name: str) -> str:
    """The CSV column of ``quantity`` (a key of :data:`CSV_QUANTITIES`, or a measurement of a platoon's link or
    car) on the signal ``name`` (a measurement, channel, ``Delta_*``, or ``link<j>``/``car<c>``).

    >>> csv_column("nu_fil", "z_gap"), csv_column("attack", "rel_speed"), csv_column("estimate", "Delta_u")
    ('nu_fil_z_gap', 'attack_rel_speed', 'estimate_Delta_u')
    >>> csv_column("gap", "link1")
    'gap_link1'

    Raises
    ------
    ParameterError
        If ``name`` is empty or a bare number (columns are named, never numbered), or ``quantity`` is empty.
    """
    q, n = str(quantity), str(name)
    if not q or not q.replace("_", "").isalnum():
        raise ParameterError(f"CSV quantity must be a name such as 'nu_fil'; got {quantity!r}")
    if not n or n.isdigit() or n.lstrip("y").isdigit():
        raise ParameterError(f"CSV column of {q!r} must be named by its signal (e.g. 'z_gap'), not numbered; "
                             f"got {name!r}")
    return f"{q}_{n}"


def describe_column(quantity: str, name: str) -> str:
    """One line describing the CSV column :func:`csv_column` ``(quantity, name)``, its unit in brackets.

    >>> describe_column("nu_fil", "z_gap")
    'EOI nu_fil (filtered output injection, eq. (EOI)) on channel z_gap [m/s]'
    >>> describe_column("attack", "u")
    'injected attack on the received u_{i-1} [m/s^2]'
    >>> describe_column("estimate", "Delta_v")
    'attack estimate Delta_hat = -G^+ nu_fil (thm:attack_est) of Delta_v [m/s]'

    Raises
    ------
    ParameterError
        If ``quantity`` is not a key of :data:`CSV_QUANTITIES`.
    """
    if quantity not in CSV_QUANTITIES:
        raise ParameterError(f"unknown CSV quantity {quantity!r}; expected one of {sorted(CSV_QUANTITIES)}")
    what, kind = CSV_QUANTITIES[quantity]
    u = injection_unit(name) if kind == "injection" else unit(name)
    sig = "the received u_{i-1}" if (quantity, name) == ("attack", "u") else name
    return f"{what} {sig} [{u}]"
