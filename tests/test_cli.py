"""The command line: outputs, and one-line errors with exit code 2."""

import os
import subprocess
import sys

import numpy as np
import pytest

from drake_formation import cli

SMALL = ["--set", "robots.count=4", "--set", "robots.mass=1.0", "--set", "duration=0.2"]


def _run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_simulate_bundled_scenario_writes_npz_and_summary(capsys, tmp_path):
    path = tmp_path / "run.npz"
    code, out, err = _run(
        capsys, "simulate", "--scenario", "paper_sync", *SMALL, "--output", str(path)
    )
    assert code == 0, err
    assert "position error (m)" in out and "sync error" in out
    with np.load(path) as data:
        for key in (
            "t",
            "q",
            "v",
            "theta",
            "omega",
            "q_desired",
            "position_error",
            "sync_error",
            "force",
            "heading_torque",
            "mass_estimate",
            "active",
            "lyapunov",
            "scenario",
        ):
            assert key in data.files, key
        assert data["q"].shape == (41, 4, 2)
        assert "robots:" in str(data["scenario"])
    assert "0.20 / 0.2 s simulated" in err  # progress on stderr


def test_simulate_a_file_with_overrides(capsys, tmp_path):
    scenario = tmp_path / "mine.yaml"
    scenario.write_text(
        "mine:\n  duration: 0.1\n  robots: {count: 4, mass: 2.0}\n"
        "  controller: {beta: 0.0, K_eps: 0.0}\n"
    )
    path = tmp_path / "out.npz"
    code, _, err = _run(
        capsys,
        "simulate",
        str(scenario),
        "--set",
        "controller.Lambda=20",
        "--output",
        str(path),
        "--quiet",
    )
    assert code == 0, err
    assert err == ""
    with np.load(path) as data:
        assert "Lambda: 20.0" in str(data["scenario"])


def test_list_bundled(capsys):
    code, out, _ = _run(capsys, "list")
    assert code == 0
    assert {"paper_sync", "paper_nonsync"} <= set(out.split())


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenario", "nope"], "unknown scenario 'nope'"),
        (
            ["--scenario", "paper_sync", "--set", "controller.betta=1"],
            "controller.betta",
        ),
        (
            ["--scenario", "paper_sync", "--set", "controller.beta=fast"],
            "controller.beta",
        ),
        (["--scenario", "paper_sync", "--set", "robots.mass=[1, 2]"], "robots.mass"),
        (["--scenario", "paper_sync", "--set", "robots.mass=-1"], "robots.mass"),
        (["--scenario", "paper_sync", "--set", "controller.K_r=-5"], "controller.K_r"),
        (
            ["--scenario", "paper_sync", "--set", "controller.period=0"],
            "controller.period must be > 0, got 0",
        ),
        (
            [
                "--scenario",
                "paper_sync",
                "--set",
                "formation.phase_deg=[0]",
                "--set",
                "robots.count=3",
                "--set",
                "robots.mass=1",
            ],
            "phase_deg",
        ),
        (
            [
                "--scenario",
                "paper_sync",
                "--set",
                "robots.count=4",
                "--set",
                "robots.mass=1",
                "--set",
                "formation.phase_deg=[0, 100, 200, 300]",
            ],
            "curve_frame",
        ),
        (["/no/such/file.yaml"], "/no/such/file.yaml"),
        (
            ["--scenario", "paper_sync", "--output", "/no/such/dir/run.npz"],
            "/no/such/dir",
        ),
        (["--scenario", "paper_sync", "--set", "duration"], "duration"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path, argv, message):
    os.chdir(tmp_path)
    code, _, err = _run(capsys, "simulate", *argv)
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_unknown_option_is_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as caught:
        cli.main(["simulate", "--bogus"])
    err = capsys.readouterr().err
    assert caught.value.code == 2
    assert err.strip() == "drake-formation: error: unrecognized arguments: --bogus"


def test_console_script_exits_2_without_traceback(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "drake_formation.cli",
            "simulate",
            "--scenario",
            "paper_sync",
            "--set",
            "controller.mode=fast",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("drake-formation: error: controller.mode")
    assert "Traceback" not in proc.stderr


def test_animate_writes_html_and_gif(capsys, tmp_path):
    run = tmp_path / "run.npz"
    assert (
        cli.main(
            [
                "simulate",
                "--scenario",
                "paper_sync",
                *SMALL,
                "--output",
                str(run),
                "--quiet",
            ]
        )
        == 0
    )
    capsys.readouterr()
    code, out, err = _run(capsys, "animate", str(run), "--fps", "10")
    assert code == 0, err
    assert (tmp_path / "run.html").stat().st_size > 100_000
    assert (tmp_path / "run.gif").read_bytes()[:4] == b"GIF8"
    assert "run.html" in out and "run.gif" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["/no/run.npz"], "RUN.npz not found"),
        (["README.md"], "cannot read README.md as a result"),
    ],
)
def test_animate_bad_input(capsys, argv, message):
    os.chdir(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    code, _, err = _run(capsys, "animate", *argv)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_a_run_stopped_early_exits_3_and_writes_its_result(capsys, tmp_path):
    path = tmp_path / "run.npz"
    code, _, err = _run(
        capsys,
        "simulate",
        "--scenario",
        "paper_sync",
        *SMALL,
        "--set",
        "controller.K_r=1e6",
        "--output",
        str(path),
        "--quiet",
    )
    assert code == 3
    assert "run stopped early" in err and "robot" in err
    assert len(err.strip().splitlines()) == 1
    with np.load(path) as data:
        assert not bool(data["complete"])
