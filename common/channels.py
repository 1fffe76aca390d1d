"""Names of the detector's signals: one scheme for the C API documentation, the CSV columns, the JSON and the figures.

The scheme (also the table "Channel names" of codegen/c/README.md):

* a **measurement** of y~ is named by the model's output: ``gap``, ``rel_speed``, ``v``, ``a``;
* a **channel** of the extended output y = [y1; z] (the order of ``nu_fil``, thresholds, ``alarm_mask`` bits)
  is named by the measurement it comes from, ``z_`` in front for a filtered one: ``rel_speed``, ``z_gap``, ...;
* an **attack** Delta = [Delta u; Delta y2] is ``Delta_u`` and ``Delta_<measurement>`` (estimates likewise);
* indices, where an array needs them, count from **0** (C order) in every document; the paper's 1-based
  y~(j) appears only next to a name, as "y~(j)" in the paper's notation.

:func:`channel_names`, :func:`delta_names` and :func:`math_label` are the one implementation; everything that
names a channel calls them.
"""

from __future__ import annotations

__all__ = ["channel_names", "delta_names", "math_label", "unit", "injection_unit", "UNITS", "MATH"]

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
