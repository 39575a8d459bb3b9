"""Robust tuning end to end through the real FMUs: the front, its scenario files, resuming, bad files."""

from __future__ import annotations

import csv
import math
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.studies.tune import dominates

from .hosts import ROOT, with_ctrl_c
from .test_campaign import SMALL

TUNE = """
name = "tiny"
campaign = "c.toml"
law = "RPD"
draws = 3
held_out = 1
stop_time = 2.0
trials = 3
seed = 4

[gains]
"K2.z" = [0.5, 16.0]
"Kp.z" = [40.0, 200.0]

[[objectives]]
metric = "rmse.z"
statistic = "p95"

[[objectives]]
metric = "chatter.z"
statistic = "median"
"""

# the campaign of tests/test_campaign.py, RPD only
CAMPAIGN = SMALL.replace('name = "small"', 'name = "c"').replace('laws = ["PD", "RPD"]', 'laws = ["RPD"]')


@pytest.fixture(scope="module")
def fmu_dir(fmus):
    return next(iter(fmus.values())).parent


def files(tmp_path, tune=TUNE) -> Path:
    (tmp_path / "c.toml").write_text(CAMPAIGN)
    (tmp_path / "t.toml").write_text(tune)
    return tmp_path / "t.toml"


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, **kw)


def complete_trials(out: Path) -> list[tuple]:
    path = out / "study.db"
    if not path.exists():
        return []
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=5) as db:
        try:
            return db.execute("SELECT number, datetime_complete FROM trials WHERE state = 'COMPLETE' "
                              "ORDER BY number").fetchall()
        except sqlite3.OperationalError:
            return []


def test_a_tiny_tuning_gives_a_non_dominated_front_whose_scenarios_run(fmu_dir, tmp_path):
    out = tmp_path / "out"
    res = cli("tune", files(tmp_path), "--serial", "--out", out, "--fmus", fmu_dir)
    assert res.returncode == 0, res.stderr
    with open(out / "pareto.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert table[0]["point"] == "defaults" and len(table) >= 2
    tune_cols = [c for c in table[0] if c.startswith("tune ")]
    front = [tuple(float(r[c]) for c in tune_cols) for r in table[1:]]
    assert not any(dominates(a, b) for a in front for b in front)
    for point in sorted((out / "front").glob("*.toml")) + [out / "best.toml"]:
        ran = cli("run", "--scenario", point, "--stop", "1", "--quiet", "--out", tmp_path / "runs", "--fmus", fmu_dir)
        assert ran.returncode == 0, ran.stderr
    assert (out / "pareto.png").exists() and "held-out" in (out / "report.md").read_text()
    print((out / "report.md").read_text())


def test_an_interrupted_tuning_keeps_its_trials_and_continues_to_the_budget(fmu_dir, tmp_path):
    spec = files(tmp_path, TUNE.replace("trials = 3", "trials = 8").replace("stop_time = 2.0", "stop_time = 20.0"))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "cosim.cli", "tune", str(spec), "--serial", "--out", str(out), "--fmus",
           str(fmu_dir), "--quiet"]
    proc = subprocess.Popen(with_ctrl_c(cmd), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    deadline = time.time() + 120
    while time.time() < deadline and len(complete_trials(out)) < 2:
        time.sleep(0.2)
    assert proc.poll() is None, "the tuning ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)
    assert proc.returncode == 130
    kept = complete_trials(out)
    assert 2 <= len(kept) < 8
    res = subprocess.run(cmd[:-1], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert f"{len(kept)} trials kept" in res.stderr and f"{8 - len(kept)} to run" in res.stderr
    final = complete_trials(out)
    assert len(final) == 8 and all(t in final for t in kept)  # the same trials, finished at the same times


@pytest.mark.parametrize("edit, needle", [
    (('"Kp.z" = [40.0, 200.0]', '"Kq.z" = [40.0, 200.0]'), "gains.Kq.z: not a Real parameter"),
    (('"Kp.z" = [40.0, 200.0]', '"Kp.z" = [0.0, 200.0]'), "gains.Kp.z = [0.0, 200.0]: Kp.z must stay > 0"),
    (('"Kp.z" = [40.0, 200.0]', '"Kp.z" = [200.0, 40.0]'), "low must be below high"),
    (("seed = 4", "seed = 4\nobjectives = []"), "objectives must be a non-empty list"),
    (('statistic = "p95"', 'statistic = "p99"'), "objectives[0].statistic = 'p99'"),
])
def test_a_bad_tuning_file_is_exit_2_naming_the_field(fmu_dir, tmp_path, edit, needle):
    text = TUNE.replace(*edit)
    if "objectives = []" in text:
        text = text[: text.index("[[objectives]]")]
    res = cli("tune", files(tmp_path, text), "--serial", "--out", tmp_path / "out", "--fmus", fmu_dir)
    print(res.stderr.strip())
    assert res.returncode == 2 and needle in res.stderr and "Traceback" not in res.stderr


class _SmoothPool:
    """A pool whose runs are a smooth function of the gains and the draw: a stand-in for the FMUs, so the search
    alone is under test. It keeps the size of every batch it was given."""

    def __init__(self):
        self.batches = []

    def run(self, args, record):
        self.batches.append(len(args))
        for _, _, law, sample, values, _ in args:
            k2, kp = values["controller.K2.z"], values["controller.Kp.z"]
            record({"sample": sample, "law": law, "status": "ok", **values,
                    "rmse.z": (math.log(k2) - 1.0) ** 2 + 1e-3 * sample + 1.0 / kp,
                    "chatter.z": k2 * (1 + 0.1 * sample) + kp / 100.0})


def test_a_generation_asked_at_once_gives_the_trials_of_asking_one_by_one(fmu_dir, tmp_path):
    """NSGA-II's trials asked a generation at a time and their runs sent to the pool together: the same gains and
    objective values, trial by trial, as asking and telling one trial at a time; over two generations."""
    import optuna

    from cosim.studies.tune import aggregate, load_tuning, run_tuning

    tuning = load_tuning(files(tmp_path, TUNE.replace("trials = 3", "trials = 60")))
    pool = _SmoothPool()
    run_tuning(tuning, tmp_path / "out", fmu_dir=fmu_dir, progress=False, pool=pool)
    batched = optuna.load_study(study_name="tiny", storage=f"sqlite:///{tmp_path / 'out' / 'study.db'}").trials

    tune_set, _ = tuning.split()
    draws = tuning.campaign.draws()
    one_by_one = optuna.create_study(directions=["minimize"] * 2, sampler=optuna.samplers.NSGAIISampler(seed=4))
    distributions = {n: optuna.distributions.FloatDistribution(lo, hi, log=True) for n, (lo, hi) in
                     tuning.gains.items()}
    for _ in range(60):
        trial = one_by_one.ask(distributions)
        rows = []
        _SmoothPool().run([("", 0.0, "RPD", i, {**draws[i], **{f"controller.{g}": v for g, v in trial.params.items()}},
                            []) for i in tune_set], rows.append)
        one_by_one.tell(trial, [aggregate(rows, o) for o in tuning.objectives])
    assert [t.params for t in batched] == [t.params for t in one_by_one.trials]
    assert [t.values for t in batched] == [t.values for t in one_by_one.trials]
    assert [t.system_attrs["NSGAIISampler:generation"] for t in batched] == [0] * 50 + [1] * 10
    # a generation (50 trials, then the 10 left) at a time, then the defaults and the front on one batch
    assert pool.batches[:2] == [50 * len(tune_set), 10 * len(tune_set)] and len(pool.batches) == 3
