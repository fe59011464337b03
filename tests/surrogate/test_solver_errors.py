"""A failed computation (SolverError) is not bad input (InputError): generation records it per
condition and goes on; the CLI reports it as a failure of the computation (exit 1)."""

import pandas as pd
import pytest

import physics
from physics.errors import InputError, SolverError
from surrogate import cli
from surrogate.generate import run_chunk


def test_generate_records_a_condition_without_steady_state():
    # 144 km/h on a 100 m curve without cant: the leading wheels climb (no steady state)
    chunk = pd.DataFrame({"condition_id": [0, 1], "speed_m_s": [50 / 3.6, 40.0],
                          "notch": [0, 0], "curvature_1_m": [0.0, 1 / 100],
                          "cant_m": [0.0, 0.0], "friction_coefficient": [0.44, 0.44],
                          "coupler_force_n": [0.0, 0.0]})
    good, failed = run_chunk(physics.tgamma, chunk)
    assert good["condition_id"].tolist() == [0] and failed["condition_id"].tolist() == [1]
    assert failed["error"].iloc[0].startswith("SolverError: ")
    assert "no steady state found" in failed["error"].iloc[0]


@pytest.mark.parametrize("error, status", [
    (SolverError("no steady state found for the initial conditions", field="inputs"), 1),
    (InputError("must be > 0", file="scenario.toml", field="exchange_interval_s"), 2),
])
def test_cli_reports_solver_failure_as_exit_1_and_bad_input_as_exit_2(
        monkeypatch, capsys, tmp_path, error, status):
    import physics.cosim

    def failing(*args, **kwargs):
        raise error

    monkeypatch.setattr(physics.cosim, "simulate_scenario_to_dir", failing)
    rc = cli.main(["simulate", "--scenario", "data/scenarios/ahmad2023.toml", "--mode", "dt",
                   "--out", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err
    assert rc == status
    assert err.count("\n") == 1 and "Traceback" not in err
    if status == 1:
        assert err.startswith("railtwin: computation failed: field 'inputs': no steady state")
    else:
        assert err.startswith("railtwin: scenario.toml: field 'exchange_interval_s'")
