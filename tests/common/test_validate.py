"""platoon_smo.common.validate.argtype: a validator as argparse's type, the CLI's one converter."""

import argparse

import pytest

from platoon_smo.common.validate import argtype, number, out_path


def test_a_parameter_error_becomes_argparses_error_with_the_same_text():
    conv = argtype(number, "--dt", lo=0, lo_open=True)
    assert conv("0.1") == 0.1
    with pytest.raises(argparse.ArgumentTypeError, match="--dt"):
        conv("-1")


def test_the_cli_refuses_an_empty_out_by_argtype(capsys):
    from platoon_smo.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["verify", "--out", ""])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--out must name a directory" in err and err.count("\n") == 1
    with pytest.raises(argparse.ArgumentTypeError, match="--out must name a directory"):
        argtype(out_path, "--out")("  ")
