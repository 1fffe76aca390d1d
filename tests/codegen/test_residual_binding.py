"""The Python binding of a residual bundle (``codegen --residuals on``): its outputs are the C's, its mirror is checked.

``Observer`` reads the residuals' dimensions from the bundle's headers; ``run_update`` and ``update`` return
``residual``, ``residual_threshold`` and ``residual_armed``.  They are compared with two other paths through the
same library: a C driver linked to ``libsmo.a`` that prints every sample's residual outputs as hex floats (bit for
bit), and ``smo_replay``, whose ALARM lines name the residuals and print |r| and the threshold (to 4 digits).
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from platoon_smo.codegen import binding
from platoon_smo.codegen.binding import RESIDUAL_SHIFT, LayoutMismatch, Observer
from platoon_smo.codegen.bundle import write_bundle
from platoon_smo.designer.numeric import numeric_design

pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None, reason="needs make and cc")


@pytest.fixture(scope="module")
def bundle(tmp_path_factory, built_bundle):
    d = tmp_path_factory.mktemp("resbind") / "smo_bundle"
    summary = built_bundle(d, numeric_design(), ["libsmo.so", "libsmo.a", "smo_replay"], residuals=True)
    return d, summary


def _example(d):
    data = np.loadtxt(d / "example_input.csv", delimiter=",", skiprows=1)
    return data[:, 0], data[:, 1:3], data[:, 3:]


@pytest.fixture(scope="module")
def outputs(bundle):
    d, _ = bundle
    _, U, Y = _example(d)
    obs = Observer(d)
    obs.init(y_meas=Y[0])
    return obs, obs.run_update(U, Y)


def test_the_binding_reads_the_residuals_of_the_bundle(bundle, outputs):
    d, summary = bundle
    obs, out = outputs
    names = [r["name"] for r in summary["residuals"]["residuals"]]
    assert list(obs.residual_names) == names and obs.residuals.n == len(names)
    n = len(_example(d)[0])
    assert out["residual"].shape == (n, len(names)) and out["residual_threshold"].shape == (n, len(names))
    assert out["residual_armed"].shape == (n,)
    # armed after their windows (the example is healthy before 1.5 s): every window of at most 2 s is full at the end
    assert out["residual_armed"][-1] == (1 << len(names)) - 1
    armed0 = (out["residual_armed"] & 1) != 0
    assert np.isnan(out["residual"][~armed0, 0]).all() and np.isfinite(out["residual"][armed0, 0]).all()


_DRIVER = r"""
#include <stdio.h>
#include "smo_api.h"
/* rows "u_prev u y~..." on stdin (the first starts the observer); per sample: armed, alarm_mask, r, thr (hex) */
int main(void) {
    static smo_config cfg;
    static smo_state st;
    static smo_output o;
    double u[SMO_NU], y[SMO_P];
    int j, started = 0;
    smo_default_config(&cfg);
    for (;;) {
        for (j = 0; j < SMO_NU; ++j) if (scanf("%lf", &u[j]) != 1) return 0;
        for (j = 0; j < SMO_P; ++j) if (scanf("%lf", &y[j]) != 1) return 1;
        if (!started && smo_init_from_measurement(&st, &cfg, y) != SMO_OK) return 2;
        started = 1;
        if (smo_update(&st, u, y, &o) != SMO_OK) return 3;
        printf("%d %d", o.residual_armed, o.alarm_mask);
        for (j = 0; j < SMO_RES_N; ++j) printf(" %a %a", o.residual[j], o.residual_threshold[j]);
        printf("\n");
    }
}
"""


def test_the_residual_outputs_are_bit_for_bit_those_of_the_c_api(bundle, outputs, tmp_path):
    """The same samples through a C driver of the library (smo_update in C, outputs as hex floats)."""
    d, _ = bundle
    _, out = outputs
    _, U, Y = _example(d)
    (tmp_path / "drv.c").write_text(_DRIVER)
    exe = tmp_path / "drv"
    subprocess.run(["cc", "-std=c99", "-O1", "-Wall", "-Werror", "-I", str(d), str(tmp_path / "drv.c"),
                    str(d / "libsmo.a"), "-lm", "-o", str(exe)], check=True, capture_output=True)
    rows = "\n".join(" ".join(repr(float(x)) for x in np.r_[u, y]) for u, y in zip(U, Y)) + "\n"
    proc = subprocess.run([str(exe)], input=rows, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == len(U)
    got = np.array([[float.fromhex(x) for x in ln.split()[2:]] for ln in lines])
    np.testing.assert_array_equal(got[:, 0::2], out["residual"])
    np.testing.assert_array_equal(got[:, 1::2], out["residual_threshold"])
    np.testing.assert_array_equal([int(ln.split()[0]) for ln in lines], out["residual_armed"])
    np.testing.assert_array_equal([int(ln.split()[1]) for ln in lines], out["alarm_mask"])


def test_the_residual_alarms_are_those_smo_replay_prints(bundle, outputs):
    """Each ALARM line of smo_replay (the same bundle, the same samples): its time is a sample where the binding's
    alarm_mask changes, its causes are the binding's bits by detect's names, |r_j| and the threshold its values."""
    from platoon_smo.codegen.detect import _named

    d, summary = bundle
    obs, out = outputs
    t, _, _ = _example(d)
    chans = list(summary["design"]["channels"])
    proc = subprocess.run([str(d / "smo_replay"), str(d / "example_input.csv")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    alarms = [ln for ln in proc.stdout.splitlines() if " ALARM on channels " in ln]
    res_alarms = [ln for ln in alarms if "|r_" in ln]
    assert res_alarms, proc.stdout  # the example's attack from 1.5 s raises a residual
    mask = out["alarm_mask"].astype(np.int64)
    onsets = np.flatnonzero((mask != np.r_[0, mask[:-1]]) & (mask != 0))
    assert len(onsets) == len(alarms)
    for k, ln in zip(onsets, alarms):
        head, _, rest = ln.partition("  ALARM on channels ")
        assert float(head.removeprefix("t=")) == pytest.approx(t[k], abs=5e-7)
        assert rest.split("  ")[0].split(",") == _named(int(mask[k]), chans, obs.residual_names)
        printed = [p for p in rest.split("  ") if p.startswith("|r_")]
        expect = [f"|r_{j}|={abs(out['residual'][k, j]):.4g} > {out['residual_threshold'][k, j]:.4g}"
                  for j in range(obs.residuals.n) if mask[k] >> (RESIDUAL_SHIFT + j) & 1]
        assert printed == expect, ln


def test_update_gives_the_outputs_of_run_update(bundle, outputs):
    d, _ = bundle
    _, out = outputs
    _, U, Y = _example(d)
    obs = Observer(d)
    obs.init(y_meas=Y[0])
    for k in range(3000):
        o = obs.update(U[k], Y[k])
    np.testing.assert_array_equal(o["residual"], out["residual"][2999])
    np.testing.assert_array_equal(o["residual_threshold"], out["residual_threshold"][2999])
    assert o["residual_armed"] == out["residual_armed"][2999] and o["residual_armed"] != 0


def test_a_mirror_with_another_number_of_residuals_is_refused_at_load(bundle, monkeypatch):
    d, summary = bundle
    n = len(summary["residuals"]["residuals"])
    real = binding.residual_layout

    def one_less(path):
        lay = real(path)
        return binding.ResidualLayout(lay.names[:-1], lay.nx, lay.nmax, lay.nmem, lay.source)

    monkeypatch.setattr(binding, "residual_layout", one_less)
    with pytest.raises(LayoutMismatch, match=rf"struct layout mismatch .* output \d+ vs \d+, .* {n - 1} residuals"):
        Observer(d)


def test_a_residual_library_without_its_headers_is_refused(bundle, tmp_path):
    """libsmo.so alone: the binding cannot know the residuals, and the size check says so instead of misreading."""
    d, _ = bundle
    shutil.copy(d / "libsmo.so", tmp_path / "libsmo.so")
    with pytest.raises(LayoutMismatch, match="no residuals"):
        Observer(tmp_path / "libsmo.so")


def test_headers_that_disagree_with_design_json_are_refused(bundle, tmp_path):
    import json

    d, _ = bundle
    for f in ("libsmo.so", "smo_design.h", "smo_residual_design.h", "smo_residual.h"):
        shutil.copy(d / f, tmp_path / f)
    shutil.copy(d / "design.json", tmp_path / "design.json")
    Observer(tmp_path / "libsmo.so")  # the copy as it is loads
    h = tmp_path / "smo_residual.h"
    text = h.read_text()
    h.write_text(text.replace("#define SMO_ALARM_RES_SHIFT 16", "#define SMO_ALARM_RES_SHIFT 20"))
    with pytest.raises(LayoutMismatch, match="expected '#define SMO_ALARM_RES_SHIFT 16'"):
        Observer(tmp_path / "libsmo.so")  # a moved alarm bit: the struct sizes agree, the bits would not
    h.write_text(text)
    doc = json.loads((d / "design.json").read_text())
    doc["residuals"]["residuals"] = doc["residuals"]["residuals"][::-1]
    (tmp_path / "design.json").write_text(json.dumps(doc))
    with pytest.raises(LayoutMismatch, match="design.json records"):
        Observer(tmp_path / "libsmo.so")
    (tmp_path / "smo_residual_design.h").unlink()
    with pytest.raises(LayoutMismatch, match="has no smo_residual_design.h"):
        Observer(tmp_path / "libsmo.so")


def test_a_bundle_without_residuals_keeps_its_outputs(tmp_path):
    d = tmp_path / "b"
    write_bundle(numeric_design(), d)
    obs = Observer(d)
    assert obs.residuals is None and obs.residual_names == ()
    obs.init(y_meas=[7.45, 0.0, 8.0, 0.0])
    assert set(obs.update([0.0, 0.0], [7.45, 0.0, 8.0, 0.0])) == set(binding.OUTPUT_FIELDS)
