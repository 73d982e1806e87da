import json
import subprocess
import sys


def test_help_lists_subcommands():
    out = subprocess.run([sys.executable, "-m", "pdejepa.cli", "--help"], capture_output=True, text=True, check=True)
    assert "simulate" in out.stdout


def test_simulate_constant_matches_known_value():
    out = subprocess.run([sys.executable, "-m", "pdejepa.cli", "simulate", "--seeds", "0-9", "--constant", "2.5"],
                         capture_output=True, text=True, check=True)
    res = json.loads(out.stdout)
    assert abs(res["reward_mean"] - (-11.497)) < 5e-4


def test_simulate_bad_input_is_a_clear_error():
    out = subprocess.run([sys.executable, "-m", "pdejepa.cli", "simulate", "--constant", "9"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "--constant must be in [0, 4]" in out.stderr
