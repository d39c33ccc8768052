"""Row sums of real ``.POMDP`` files (issue 13): rounding is accepted, renormalised and reported once.

Cassandra's reference parser accepts a probability row whose sum is within
``1e-5`` of 1; so does ``parse_pomdp`` by default, dividing such a row by its
sum and issuing one :class:`POMDPRenormalisedWarning` that names the worst
row.  Beyond the tolerance a file is refused with its file, line, action and
state.  Every case runs on texts written here; the reference files (when
``../shared/pomdp-reference`` exists) must parse without any warning.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from ibrl.envs.pomdp import POMDPParseError, POMDPRenormalisedWarning, load_pomdp, parse_pomdp
from tests.helpers import TINY_POMDP

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "pomdp-reference"

# TINY_POMDP's line 8 is "T: open uniform"; these texts give that action's rows by hand instead
OPEN_ROWS = "T: open : left\n{left}\nT: open : right\n{right}\n"


def tiny_with(left: str, right: str = "0.5 0.5") -> str:
    return TINY_POMDP.replace("T: open uniform\n", OPEN_ROWS.format(left=left, right=right))


def line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if line.startswith(needle))


def test_row_off_by_5e6_loads_renormalised_and_the_warning_names_it():
    text = tiny_with("0.500005 0.5", right="0.499997 0.5")  # sums 1.000005 (the worst) and 0.999997
    with pytest.warns(POMDPRenormalisedWarning) as record:
        m = parse_pomdp(text, source="real.POMDP")
    assert len(record) == 1  # one warning for the whole file
    msg = str(record[0].message)
    line = line_of(text, "T: open : left")
    assert msg.startswith("real.POMDP: 2 probability rows summed to 1 only within 1e-05 and were renormalised")
    assert f"'T: open : left' (action 'open', state 'left') on line {line}, sums to 1.000005" in msg
    np.testing.assert_array_equal(m.T[1, 0], np.array([0.500005, 0.5]) / (0.500005 + 0.5))
    np.testing.assert_array_equal(m.T[1, 1], np.array([0.499997, 0.5]) / (0.499997 + 0.5))
    assert abs(m.T[1].sum(axis=1) - 1.0).max() <= 2e-16


def test_row_off_by_2e5_is_refused_naming_file_line_and_state():
    text = tiny_with("0.50002 0.5")
    with pytest.raises(POMDPParseError) as info:
        parse_pomdp(text, source="real.POMDP")
    line = line_of(text, "T: open : left")
    assert str(info.value).startswith(f"real.POMDP:{line}: transition probabilities 'T: open : left' "
                                      "(action 'open', state 'left') sum to 1.00002")
    assert info.value.line == line and "tolerance 1e-05" in str(info.value)


def test_observation_rows_and_start_are_renormalised_too(tmp_path):
    text = (TINY_POMDP.replace("observations: hl hr\n", "observations: hl hr\nstart: 0.4999995 0.5\n")
            .replace("0.85 0.15\n0.15 0.85", "0.85 0.15\n0.15 0.850004"))
    path = tmp_path / "obs.POMDP"
    path.write_text(text)
    with pytest.warns(POMDPRenormalisedWarning) as record:
        m = load_pomdp(path)
    assert len(record) == 1
    msg = str(record[0].message)
    assert msg.startswith(f"{path}: 2 probability rows")  # the O row and start
    assert "'O: listen : right' (action 'listen', end state 'right')" in msg and "1.000004" in msg
    np.testing.assert_array_equal(m.start, np.array([0.4999995, 0.5]) / (0.4999995 + 0.5))
    np.testing.assert_array_equal(m.O[0, 1], np.array([0.15, 0.850004]) / (0.15 + 0.850004))


def test_exact_rows_are_kept_as_written_without_a_warning():
    # 0.1 + 0.2 + 0.7 is not 1.0 in floating point; rounding of the sum is no reason to touch the row
    text = TINY_POMDP.replace("states: left right", "states: left right mid").replace(
        "T: open uniform", "T: open : * \n0.1 0.2 0.7").replace("T: listen identity", "T: listen identity")
    text = text.replace("O: listen\n0.85 0.15\n0.15 0.85", "O: listen\n0.85 0.15\n0.15 0.85\n0.3 0.7")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = parse_pomdp(text)
    assert m.T[1, 2].tolist() == [0.1, 0.2, 0.7]


def test_atol_tightens_and_loosens():
    text = tiny_with("0.500005 0.5")
    with pytest.raises(POMDPParseError, match="tolerance 1e-06"):
        parse_pomdp(text, atol=1e-6)
    loose = tiny_with("0.5002 0.5")  # off by 2e-4: kept as written when the user allows 1e-3
    with pytest.warns(POMDPRenormalisedWarning, match=r"1 row off by more than 1e-05 was kept as written"):
        m = parse_pomdp(loose, atol=1e-3)
    assert m.T[1, 0].tolist() == [0.5002, 0.5]


def test_rows_given_entry_by_entry_and_never_given():
    text = TINY_POMDP.replace("T: open uniform\n", "T: open : left : left 0.5\nT: open : left : right 0.500001\n"
                                                   "T: open : right uniform\n")
    with pytest.warns(POMDPRenormalisedWarning, match="on line 9, sums to 1.000001"):
        parse_pomdp(text)  # the last line that set the row is named
    with pytest.raises(POMDPParseError, match="no transition probabilities were given for action 'open', state 'right'"):
        parse_pomdp(TINY_POMDP.replace("T: open uniform\n", "T: open : left uniform\n"))


@pytest.mark.skipif(not REFERENCE.is_dir(), reason=f"reference .POMDP files not found at {REFERENCE}")
@pytest.mark.parametrize("name", ["tiger_aaai.POMDP", "shuttle_95.POMDP", "light_maze.POMDP", "Hallway.pomdp"])
def test_reference_files_parse_without_renormalising(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = load_pomdp(REFERENCE / name)
    assert m.n_states >= 2 and m.nbytes < 200_000


def test_pomdp_file_config_declares_atol_and_terminal_states(tmp_path):
    path = tmp_path / "t.POMDP"
    path.write_text(tiny_with("0.50002 0.5"))  # off by 2e-5: needs env.atol=1e-4
    GlobalHydra.instance().clear()
    with initialize_config_module("ibrl.conf", version_base="1.3"):
        cfg = compose("config", overrides=["env=pomdp_file", f"env.path={path}", "env.atol=1e-4",
                                           "env.terminal_states=[right]"])
    GlobalHydra.instance().clear()
    assert cfg.env.atol == 1e-4 and list(cfg.env.terminal_states) == ["right"]
    from ibrl.experiment.build import build_env

    with pytest.warns(POMDPRenormalisedWarning):
        env = build_env(cfg.env)
    assert env.unwrapped.terminal_states == (1,)
    assert env.unwrapped.model.T[1, 0].tolist() == [0.50002, 0.5]
