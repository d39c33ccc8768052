"""docs/results/popgym/compare.py: ibrl's best agent per task against the deep baseline's rows, at the same seeds."""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def compare():
    spec = importlib.util.spec_from_file_location("popgym_compare", ROOT / "docs" / "results" / "popgym" / "compare.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run(folder: Path, task: str, agent: str, seed: int, curve: dict[int, float]) -> None:
    (folder / ".hydra").mkdir(parents=True)
    (folder / ".hydra" / "overrides.yaml").write_text(f"- agent={agent}\n- env.task={task}\n- seed={seed}\n")
    (folder / "metrics.json").write_text(json.dumps({"seed": seed}))
    with (folder / "evaluations.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["step", "normalised_return_mean"])
        writer.writerows(sorted(curve.items()))


def _baseline(path: Path, rows: list[tuple[str, int, int, float, str]]) -> None:
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["task", "seed", "budget", "normalised_return_mean", "settings"])
        writer.writerows(rows)


def test_best_agent_is_the_max_of_means_at_the_baselines_seeds(compare, tmp_path):
    sweep = tmp_path / "sweep"
    k = 0
    for seed, (a, b) in enumerate([(0.9, 0.5), (0.1, 0.5), (0.2, 0.5)]):  # means over 0-2: a 0.4, b 0.5
        for agent, value in (("nsm", a), ("nsm_obs", b), ("random", 1.0)):  # random never counts as ibrl's best
            _run(sweep / str(k), "RepeatFirstEasy", agent, seed, {10000: value, 100000: value})
            k += 1
    _run(sweep / str(k), "HigherLowerEasy", "nsm", 0, {10000: 0.1, 100000: 0.3})
    _run(sweep / str(k + 1), "HigherLowerEasy", "nsm", 5, {10000: 0.9, 100000: 0.9})  # not a baseline seed
    base = tmp_path / "deep.csv"
    _baseline(base, [("RepeatFirstEasy", s, 100000, 0.45, "small") for s in range(3)]
              + [("RepeatFirstEasy", s, 10000, 0.6, "small") for s in range(3)]
              + [("HigherLowerEasy", s, 100000, 0.4, "small") for s in (0, 1)]
              + [("HigherLowerEasy", 0, 100000, -1.0, "sb3c-defaults"), ("AutoencodeEasy", 0, 100000, 0.0, "small")])
    lines = compare.compare(sweep, base, "small", [10000, 100000])
    text = "\n".join(lines)
    assert "| RepeatFirstEasy | 100,000 | nsm_obs (of 2) | 0.500 ± 0.000 | 0.450 ± 0.000 | 0,1,2 | yes |" in text
    assert "| RepeatFirstEasy | 10,000 | nsm_obs (of 2) | 0.500 ± 0.000 | 0.600 ± 0.000 | 0,1,2 | no |" in text
    # HigherLower: only seed 0 is on both sides, and the defaults' row is not the small one
    assert "| HigherLowerEasy | 100,000 | nsm (of 1) | 0.300 | 0.400 | 0 | no |" in text
    assert "AutoencodeEasy | 100,000 | – | – | 0.000 | – | no ibrl run at the baseline's seeds |" in text
    assert lines[-1].startswith("ibrl ≥ baseline on 1 of 2 tasks at 100,000 steps")
    assert "intervals apart on 1)" in lines[-1]  # RepeatFirst: 0.5 ± 0 against 0.45 ± 0
    assert "0 of 1 at 10,000" in lines[-1]


def test_agents_restricts_the_candidates_to_an_agent_fixed_in_advance(compare, tmp_path):
    sweep = tmp_path / "sweep"
    for k, (agent, value) in enumerate((("nsm", 0.2), ("nsm_obs", 0.9))):
        _run(sweep / str(k), "RepeatPreviousEasy", agent, 0, {100000: value})
    base = tmp_path / "deep.csv"
    _baseline(base, [("RepeatPreviousEasy", 0, 100000, 0.5, "trained")])
    best = "\n".join(compare.compare(sweep, base, "trained", [100000]))
    fixed = compare.compare(sweep, base, "trained", [100000], agents=["nsm"])
    assert "| RepeatPreviousEasy | 100,000 | nsm_obs (of 2) | 0.900 | 0.500 | 0 | yes |" in best
    assert "| RepeatPreviousEasy | 100,000 | nsm (of 1) | 0.200 | 0.500 | 0 | no |" in fixed
    assert fixed[-1].startswith("ibrl ≥ baseline on 0 of 1 tasks at 100,000 steps")
