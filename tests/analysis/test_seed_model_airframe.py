"""(22)-(23) are ALIV3's matrices: `--from seed` refuses another airframe (issue 13).

Designing on the seed's printed B for a vehicle of another mass or arm would give that vehicle
ALIV3's gains without a word; the command says to design on the airframe's own linearisation.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import pytest

from aliv.airframe_file import airframe_toml
from aliv.main import main
from analysis.control.linear_model import SeedModelError, seed_describes, seed_model
from analysis.model.airframe import ALIV3


def _aliv(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "aliv.main", *argv],
                          capture_output=True, text=True, timeout=120)


def test_seed_model_describes_aliv3_only():
    assert seed_describes(ALIV3)
    # what (23) cannot see is still ALIV3
    assert seed_describes(replace(ALIV3, motor_time_constant_s=0.05, servo_pwm_max_us=1900.0))
    assert not seed_describes(replace(ALIV3, mass_kg=2.2))
    assert not seed_describes(replace(ALIV3, arm_m=0.25))
    with pytest.raises(SeedModelError, match="--from model"):
        seed_model(replace(ALIV3, mass_kg=2.2), strict=True)
    seed_model(replace(ALIV3, mass_kg=2.2))  # not strict: an approximation on purpose


def test_lqr_from_seed_refuses_another_airframe_in_one_line(tmp_path, capsys):
    other = tmp_path / "other.toml"
    other.write_text(airframe_toml(ALIV3).replace("mass_kg = 1.903", "mass_kg = 2.2"))
    proc = _aliv("model", "lqr", "--from", "seed", "--airframe", str(other))
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert "--from model" in proc.stderr
    # the same file with --from model designs, and ALIV3's own file with --from seed too
    assert main(["model", "lqr", "--from", "model", "--airframe", str(other), "--json"]) == 0
    same = tmp_path / "aliv3.toml"
    same.write_text(airframe_toml(ALIV3))
    assert main(["model", "lqr", "--from", "seed", "--airframe", str(same), "--json"]) == 0
    capsys.readouterr()


def test_scenario_gains_from_seed_refuses_another_airframe(tmp_path):
    other = tmp_path / "other.toml"
    other.write_text(airframe_toml(ALIV3).replace("arm_m = 0.32", "arm_m = 0.25"))
    proc = _aliv("scenario", "att-step-roll", "--airframe", str(other))
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "--gains-from model" in proc.stderr
