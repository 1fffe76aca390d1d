"""platoon_smo: sliding-mode-observer cyber-attack detectors for CACC platoons, machine-checked.

The toolkit behind Keijzer & Ferrari, *Detection of Network and Sensor Cyber-Attacks in Platoons of
Cooperative Autonomous Vehicles: a Sliding-Mode Observer Approach*.  This module is the small public
facade; the layers are subpackages (data flows one way, each knows only the ones below it):

=========================  =====================================================================
``platoon_smo.common``     errors, atomic report writing, progress, rounding (layer 0)
``platoon_smo.designer``   the symbolic model, the extended system, T, the 120 designs (layer 1)
``platoon_smo.proofs``     a verdict on every claim of the paper, the errata (layer 2)
``platoon_smo.codegen``    CasADi C code of the observer and detector, the deploy bundle (layer 3)
``platoon_smo.simulation`` the closed-loop platoon with the generated C in the loop (layer 4)
``platoon_smo.attack``     worst-case undetected attacks, cvxpy + Clarabel (layer 5)
``platoon_smo.cli``        the ``platoon-smo`` console script and ``report`` (the top)
=========================  =====================================================================

Imports are lazy: ``import platoon_smo`` loads none of sympy, CasADi or cvxpy until a function
needs them.

Examples
--------
>>> import platoon_smo
>>> P = platoon_smo.load_params()          # Table 1 of the paper, validated
>>> P.rho
(11.5, 11.0, 11.0, 11.0)
"""

from __future__ import annotations

from importlib import metadata as _metadata
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from platoon_smo.designer.enumerate import DesignResult, DesignSpace
    from platoon_smo.designer.numeric import NumericDesign
    from platoon_smo.designer.params import Params

__all__ = ["load_params", "enumerate_designs", "evaluate_design", "numeric_design", "to_statespace",
           "generate_bundle", "observer", "simulate", "__version__"]

try:  # the one place the version is written is pyproject.toml
    __version__ = _metadata.version("platoon-smo")
except _metadata.PackageNotFoundError:  # a source tree imported without being installed (bench/_baseline.py)
    __version__ = "0+unknown"


def load_params(path: str | Path | None = None) -> Params:
    """Load and validate a parameter file (TOML); default Table 1 of the paper.

    Parameters
    ----------
    path : str or Path, optional
        The TOML file; None loads the shipped ``designer/data/table1.toml``.

    Returns
    -------
    Params
        Frozen, validated parameters (SI units).

    Raises
    ------
    ParameterError
        A missing, unknown, non-finite or out-of-range value; the message names the key, the value
        and what was expected.

    Examples
    --------
    >>> import platoon_smo
    >>> platoon_smo.load_params().r_tau          # Table 1: r_tau = 1.1
    1.1
    """
    from platoon_smo.designer.params import load_params as _load

    return _load(path)


def enumerate_designs(params: Params | None = None, model=None, progress: bool | None = False) -> DesignSpace:
    """Every design (T_y, h) of a model with each assumption decided exactly (Sec. V).

    Parameters
    ----------
    params : Params, optional
        Default Table 1.  Its values are used for the numeric cross-check only: the verdicts hold
        for all positive parameter values off the degenerate set they list.
    model : LinearModel, optional
        Default the one the parameter file names (``cacc2``, the paper's two-car model).
    progress : bool or None
        Draw a progress bar on stderr (None: only on a terminal).

    Returns
    -------
    DesignSpace
        ``.designs`` (120 for the paper's model), ``.chosen`` (the Sec. V rule), ``.get(order, h)``.

    Examples
    --------
    >>> import platoon_smo
    >>> space = platoon_smo.enumerate_designs()     # about 8 s
    >>> len(space.designs), space.chosen.order, space.chosen.h
    (120, (2, 1, 3, 4), 3)
    """
    from platoon_smo.designer.enumerate import enumerate_designs as _enum
    from platoon_smo.designer.model import model_for
    from platoon_smo.designer.params import load_params as _load

    params = params or _load()
    return _enum(model or model_for(params), params, progress=progress)


def evaluate_design(order=(2, 1, 3, 4), h: int = 3, model=None) -> DesignResult:
    """One design's assumptions (`ass:polesE`, `ass:polesF`, `ass:rank`) decided exactly.

    Parameters
    ----------
    order : sequence of int
        1-based indices of y~ in the rows of T_y y~ (the paper's T_y = [e2 e1 e3 e4] is (2, 1, 3, 4)).
    h : int
        Filter dimension: y2 = ``order[p-h:]`` is filtered into the state equation.
    model : LinearModel, optional
        Default the paper's ``cacc2``.

    Returns
    -------
    DesignResult
        ``.family_verdict("selection")`` etc.

    Examples
    --------
    >>> import platoon_smo
    >>> d = platoon_smo.evaluate_design((2, 1, 3, 4), 3)
    >>> d.family_verdict("selection")["all"]       # the paper's design, state-selection T
    True
    >>> d.family_verdict("min_norm")["ass:polesE"]   # not with the minimum-norm T (thm:obsdesign)
    False
    """
    from platoon_smo.designer.enumerate import evaluate_design as _eval
    from platoon_smo.designer.model import cacc2

    return _eval(model or cacc2(), tuple(order), int(h))


def numeric_design(order=(2, 1, 3, 4), h: int = 3, params: Params | None = None, **kw) -> NumericDesign:
    """A design evaluated at the parameter values: every block of eq. (SMO_system) and the gains.

    Parameters
    ----------
    order, h : the design; default the chosen design of Sec. V.
    params : Params, optional
        Default Table 1.
    **kw
        Passed to :func:`platoon_smo.designer.numeric.numeric_design` (``family``, ``witness``, ...).

    Returns
    -------
    NumericDesign
        ``A11 .. F2`` (float arrays), ``rho``, ``A_nu``, the exact ``transformed`` blocks.

    Raises
    ------
    AssumptionViolated
        If no T of the family satisfies `ass:polesE` (the observer does not exist).

    Examples
    --------
    >>> import platoon_smo
    >>> nd = platoon_smo.numeric_design()
    >>> nd.A11.shape, nd.p, nd.h
    ((5, 5), 4, 3)
    """
    from platoon_smo.designer.numeric import numeric_design as _nd

    return _nd(tuple(order), int(h), params=params, **kw)


def to_statespace(nd: NumericDesign, kind: str = "plant"):
    """A design as a python-control ``StateSpace`` with named signals (optional extra ``control``).

    Parameters
    ----------
    nd : NumericDesign
        From :func:`numeric_design`.
    kind : {"plant", "error"}
        The extended plant (A_e, [B_e E_e F_e], C_e) of Sec. II-C, or the observer error system of
        eq. (SMO_err_dyn) with the injection nu as an input.

    Returns
    -------
    control.StateSpace

    Examples
    --------
    >>> import platoon_smo
    >>> err = platoon_smo.to_statespace(platoon_smo.numeric_design(), "error")
    >>> err.noutputs, list(err.output_labels)[:2]
    (4, ['e_y_rel_speed', 'e_y_gap'])
    """
    from platoon_smo.designer.interop import to_statespace as _ss

    return _ss(nd, kind)


def generate_bundle(out_dir: str | Path, nd: NumericDesign | None = None, **kw) -> dict:
    """Generate the C deploy bundle (CasADi) of a design into ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
        Created if missing; receives ``smo_generated.c``, ``smo_api.[ch]``, ``Makefile``, ...
    nd : NumericDesign, optional
        Default the chosen design at Table 1.
    **kw
        ``dt``, ``method`` ("euler" | "rk4"), ``threshold_mode``, ``t_transient``, ``epsilon``, ...
        (see :func:`platoon_smo.codegen.bundle.write_bundle`).

    Returns
    -------
    dict
        The bundle summary (also written as ``design.json``).

    Examples
    --------
    >>> import platoon_smo, tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> summary = platoon_smo.generate_bundle(d)
    >>> sorted(p.name for p in d.iterdir())[:3]
    ['Makefile', 'README.md', 'design.json']
    """
    from platoon_smo.codegen.bundle import write_bundle
    from platoon_smo.designer.numeric import numeric_design as _nd

    return write_bundle(nd or _nd(), out_dir, **kw)


def observer(bundle: str | Path):
    """The generated C of a deploy bundle, loaded through ctypes: one observer instance.

    Parameters
    ----------
    bundle : str or Path
        A bundle directory (``DIR/smo_bundle`` of ``platoon-smo codegen``, or of :func:`generate_bundle`;
        built with ``make`` if needed) or its ``libsmo.so``.

    Returns
    -------
    platoon_smo.codegen.binding.Observer
        ``init(y_meas=...)`` (a trust point, as ``smo_init_from_measurement``), then
        ``run_update(U, Y)``: a whole recording, U (n, 2) = [u_prev, u] and Y (n, p) = y~ in the bundle's
        order, one row per dt, NaN for a missing value, through ``smo_update`` (the fault policy) in one C
        loop (``smo_run_update``); it returns the fields of ``smo_output`` stacked (``alarm``,
        ``alarm_mask``, ``phase``, ``events``, ``nu_fil``, ``threshold``, ``threshold_lo``, ``estimate``, ...).
        ``run(U, Y)`` is the same through the raw ``smo_step`` (it stops at the first bad sample);
        ``update`` / ``step`` take one sample.  ``platoon-smo detect`` resamples a car's log into U and Y.

    Examples
    --------
    >>> import numpy as np, platoon_smo
    >>> obs = platoon_smo.observer("/tmp/r/smo_bundle")          # doctest: +SKIP
    >>> Y = np.tile([7.1, 0.0, 8.0, 0.0], (30000, 1)); U = np.zeros((30000, 2))  # 3 s at 10 kHz, at rest
    >>> obs.init(y_meas=Y[0])                                     # doctest: +SKIP
    >>> out = obs.run_update(U, Y)                                # doctest: +SKIP
    >>> bool(out["alarm"].any()), int(out["phase"][-1])           # doctest: +SKIP
    (False, 0)
    """
    from platoon_smo.codegen.binding import Observer

    return Observer(bundle)


def simulate(scenarios=("healthy",), params: Params | None = None, out: str | Path | None = None, **kw) -> dict:
    """Simulate scenarios of Sec. VI with the generated C observer in the loop, and check them.

    Parameters
    ----------
    scenarios : sequence of str
        Among "healthy", "quantifiable", "stealthy", "nonstealthy".
    params : Params, optional
        Default Table 1.
    out : str or Path, optional
        Where to write ``sim_<scenario>.csv/.json``; None writes nothing.
    **kw
        ``seed``, ``vehicles``, ``link``, ``t_end``, ``dt``, ``nd`` (see
        :func:`platoon_smo.simulation.run.simulate`).

    Returns
    -------
    dict
        Scenario name -> Outcome (``.summary`` holds the checks with their margins).

    Examples
    --------
    >>> import platoon_smo
    >>> res = platoon_smo.simulate(["healthy"], t_end=16.0, healthy_seeds=1)  # compiles the C loop once
    >>> res["healthy"].summary["all_pass"]
    True
    """
    from platoon_smo.simulation.run import simulate as _sim

    return _sim(list(scenarios), params=params, out=None if out is None else Path(out), **kw)
