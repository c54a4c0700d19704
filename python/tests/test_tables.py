"""A run's outputs as Parquet tables: pandas reads them with the CSV's values."""

import json
import math

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

import fleet
from fleet.gym import VectorEnvironment

from conftest import EXAMPLES, balanced, cartpole_supervisor


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("tables") / "run"
    envs = gym.make_vec("CartPole-v1", num_envs=16, vectorization_mode="sync", max_episode_steps=100)
    env = VectorEnvironment(envs, supervisor=cartpole_supervisor, success=balanced)
    fleet.run(EXAMPLES / "gym_cartpole.ron", steps=150, out=out, trace=True, quiet=True, environment=env)
    return out


def test_metrics_parquet_holds_the_csvs_values(run_dir):
    written = fleet.export(run_dir)
    assert set(written) == {"metrics", "trace", "dataset"}
    csv = pd.read_csv(run_dir / "metrics.csv")
    parquet = pd.read_parquet(run_dir / "metrics.parquet")
    assert list(parquet.columns) == list(csv.columns)
    assert len(parquet) == len(csv) == 150
    for column in csv.columns:
        a, b = csv[column].to_numpy(dtype=float), parquet[column].to_numpy(dtype=float)
        assert np.array_equal(np.isnan(a), np.isnan(b)), column
        assert np.array_equal(a[~np.isnan(a)], b[~np.isnan(b)]), column
    assert parquet["successes"].dtype == np.int64
    # ROHE is empty while no human has acted: null in the table, as in the CSV.
    assert parquet["rohe"].isna().sum() == csv["rohe"].isna().sum()


def test_trace_parquet_holds_every_line(run_dir):
    fleet.export(run_dir)
    lines = [json.loads(l) for l in (run_dir / "trace.jsonl").read_text().splitlines()]
    table = pd.read_parquet(run_dir / "trace.parquet")
    assert len(table) == len(lines)
    for k in (0, 37, len(lines) - 1):
        row, line = table.iloc[k], lines[k]
        assert row["t"] == line["t"]
        assert list(row["rank"]) == line["rank"]
        assert list(row["human_of"]) == line["human_of"]
        assert list(row["mode"]) == line["mode"]
        assert list(row["constraint"]) == line["constraint"]


def test_the_dataset_is_the_humans_pairs(run_dir):
    before = sorted(p.name for p in run_dir.iterdir())
    tables = fleet.load(run_dir)
    assert sorted(p.name for p in run_dir.iterdir()) == before, "load reads and writes nothing"
    dataset = tables["dataset"].to_pandas()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert len(dataset) == summary["dataset_size"] > 0
    assert list(dataset.columns) == ["t", "robot", "human", "observation", "action"]
    assert all(len(o) == 4 for o in dataset["observation"])
    # CartPole's supervisor pushed left (0) or right (1): what it did at each observation.
    for obs, action in zip(dataset["observation"][:50], dataset["action"][:50]):
        x, x_dot, theta, theta_dot = obs
        assert action[0] == float(theta + 0.5 * theta_dot + 0.05 * x + 0.1 * x_dot > 0)
    assert dataset["human"].max() < 2
    assert tables["metrics"].num_rows == 150


def test_export_of_a_directory_that_is_no_run_is_refused(tmp_path):
    with pytest.raises(fleet.FleetError, match="metrics.csv"):
        fleet.export(tmp_path)
