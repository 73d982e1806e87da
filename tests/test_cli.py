import json
import subprocess
import sys

from pdejepa.cli import main


def test_help_lists_subcommands():
    """The installed entry point itself, in its own process; the commands below go through the
    same ``main`` in this process (a subprocess costs seconds of start-up here)."""
    out = subprocess.run([sys.executable, "-m", "pdejepa.cli", "--help"], capture_output=True, text=True, check=True)
    assert "simulate" in out.stdout


def test_simulate_constant_matches_known_value(capsys):
    assert main(["simulate", "--seeds", "0-9", "--constant", "2.5"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert abs(res["reward_mean"] - (-11.497)) < 5e-4


def test_simulate_bad_input_is_a_clear_error(capsys):
    assert main(["simulate", "--constant", "9"]) == 2
    assert "--constant must be in [0, 4]" in capsys.readouterr().err


def test_ctrl_c_while_the_commands_load_is_one_line(capsys, monkeypatch):
    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr("pdejepa.cli.build_parser", interrupted)
    assert main(["simulate", "--constant", "2.5"]) == 130
    assert capsys.readouterr().err.strip() == "pdejepa: interrupted while starting; nothing was written"


def test_an_unknown_option_is_one_line_naming_its_command(capsys, tmp_path):
    assert main(["evaluate", "--controller", "constant-2.5", "--seeds", "0", "--bogus", "1", "--out",
                 str(tmp_path / "x")]) == 2
    assert capsys.readouterr().err.strip() == ("pdejepa evaluate: error: unrecognized arguments: --bogus 1 "
                                               "(see pdejepa evaluate --help)")
    assert not (tmp_path / "x").exists()
