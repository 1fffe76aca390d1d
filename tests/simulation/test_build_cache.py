"""The build cache loads only libraries it built (a planted libsimloop.so is not loaded, its constructor
never runs).  A library whose constructor writes a marker file shows whether it was loaded."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from platoon_smo.common.buildcache import load_verified, record, verify

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

_PLANT = r"""
#include <stdio.h>
__attribute__((constructor)) static void planted(void) {
    FILE *f = fopen("%s", "w"); if (f) { fputs("constructor ran", f); fclose(f); }
}
int sim_sizeof_state(void) { return 1; }
"""


def _planted_lib(path, marker):
    src = path.with_suffix(".c")
    src.write_text(_PLANT % marker)
    subprocess.run(["gcc", "-shared", "-fPIC", "-o", str(path), str(src)], check=True)
    src.unlink()
    os.chmod(path, 0o755)
    return path


def test_a_planted_library_is_not_loaded(tmp_path):
    marker = tmp_path / "marker"
    lib = _planted_lib(tmp_path / "libsimloop.so", marker)
    loaded, why = load_verified(lib, "key1")
    assert loaded is None and "no sidecar" in why
    assert not marker.exists()


def test_a_recorded_library_is_loaded_and_any_change_is_refused(tmp_path):
    marker = tmp_path / "marker"
    d = tmp_path / "k"
    d.mkdir()
    lib = _planted_lib(d / "libsimloop.so", marker)
    record(lib, "key1")
    assert verify(lib, "key2") == "its sidecar names another key ('key1')"
    loaded, why = load_verified(lib, "key1")
    assert why is None and loaded.sim_sizeof_state() == 1 and marker.exists()
    marker.unlink()
    with open(lib, "ab") as fh:  # one byte appended: another library
        fh.write(b"\0")
    assert load_verified(lib, "key1") == (None, "its SHA-256 differs from the one recorded after the build")
    assert not marker.exists()


def test_a_library_others_can_write_is_refused(tmp_path):
    d = tmp_path / "k"
    d.mkdir()
    lib = _planted_lib(d / "libsimloop.so", tmp_path / "marker")
    record(lib, "key1")
    os.chmod(lib, 0o777)
    assert verify(lib, "key1") == "the library is writable by group or others"
    os.chmod(lib, 0o755)
    os.chmod(d, 0o777)
    assert verify(lib, "key1") == "its directory is writable by group or others"


def test_build_driver_rebuilds_over_a_planted_library(tmp_path, capsys):
    """The real cache: plant a library under the key of the chosen design; the driver must not load it."""
    from platoon_smo.designer.numeric import numeric_design
    from platoon_smo.simulation.driver import build_driver

    nd = numeric_design()
    first = build_driver(nd, build_root=tmp_path)
    marker = tmp_path / "marker"
    os.unlink(first.path)
    _planted_lib(first.path, marker)  # same path, no matching sidecar hash
    again = build_driver(nd, build_root=tmp_path)
    assert not marker.exists(), "the planted library's constructor ran"
    assert "ignoring the cached" in capsys.readouterr().err
    assert again.path == first.path and again.lib.sim_sizeof(3) > 1
    assert verify(again.path, again.path.parent.name) is None
    assert [n for n in os.listdir(again.path.parent) if n.startswith(".")] == []  # no build temporaries
