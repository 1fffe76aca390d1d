"""The command protocol: every registered command is read into a checked Command, and a misspelled,
missing or mistyped declaration is an error instead of a silently kept default."""

import sys
import types

import pytest

from platoon_smo.cli import COMMANDS, PROTOCOL, Command, command


def _module(name: str, **attrs) -> str:
    mod = types.ModuleType(name)
    mod.HELP = "a test command"
    mod.add_arguments = lambda p: None
    mod.run = lambda args: 0
    for k, v in attrs.items():
        if v is None:
            delattr(mod, k)
        else:
            setattr(mod, k, v)
    sys.modules[name] = mod
    return name


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_registered_command_reads_as_its_module_declares(name):
    cmd = command(name)
    mod = sys.modules[COMMANDS[name]]
    assert cmd.name == name and cmd.help == mod.HELP and cmd.run is mod.run
    for attr, (field, _, _) in PROTOCOL.items():
        default = Command.__dataclass_fields__[field].default
        assert getattr(cmd, field) is getattr(mod, attr, default), (name, attr)


@pytest.mark.parametrize("attr, closest", [("WRITE", "WRITES"), ("Seeded", "SEEDED"), ("STAGE", "STAGED"),
                                           ("output", "outputs"), ("validates", "validate")])
def test_a_misspelled_declaration_is_an_error(monkeypatch, attr, closest):
    name = _module(f"_cmd_misspelled_{attr}", **{attr: False})
    with pytest.raises(TypeError, match=f"did you mean '{closest}'"):
        Command.from_module("t", name)


def test_a_missing_or_mistyped_declaration_is_an_error():
    with pytest.raises(TypeError, match=r"does not declare \['run'\]"):
        Command.from_module("t", _module("_cmd_no_run", run=None))
    with pytest.raises(TypeError, match="WRITES must be True or False"):
        Command.from_module("t", _module("_cmd_writes_text", WRITES="no"))
    with pytest.raises(TypeError, match="HELP must be a non-empty str"):
        Command.from_module("t", _module("_cmd_no_help", HELP=" "))
    with pytest.raises(TypeError, match="unexpected keyword argument 'writess'"):
        Command("t", "m", "help", lambda p: None, lambda a: 0, writess=False)


def test_the_cli_uses_the_declaration(monkeypatch, tmp_path, capsys):
    """A command that declares WRITES = False gets no --force and runs without staging."""
    from platoon_smo.cli import main

    ran = []
    name = _module("_cmd_reader", WRITES=False, run=lambda args: ran.append(args.out) or 0)
    monkeypatch.setitem(COMMANDS, "reader", name)
    assert main(["reader", "--out", str(tmp_path / "o")]) == 0 and ran == [tmp_path / "o"]
    assert not (tmp_path / "o").exists()
    with pytest.raises(SystemExit):
        main(["reader", "--force"])
    assert "unrecognized arguments: --force" in capsys.readouterr().err
