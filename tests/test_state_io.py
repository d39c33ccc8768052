"""State files (ibrl.core.state_io, persistence.save_state/load_state): exact round trips, safe loading.

A round trip gives back the same tree, bit for bit (NaN and -0.0 floats,
array dtypes and bytes, generator states), with shared objects shared and
cycles closed.  Loading never runs code from a file: a pickle whose
``__reduce__`` would write a marker file is refused inside a valid, checksummed
container (as an old format-1 file, as a format-2 payload, as an object array
inside the ``.npz``), and so is a document naming a class outside the
allow-list, which is not even imported; the marker never appears.
"""

from __future__ import annotations

import array
import collections
import io
import json
import math
import os
import pickle
import shlex
import subprocess
import sys
import threading

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ibrl
from ibrl.agents import make_agent
from ibrl.agents.base import AGENT_KIND, BaseAgent
from ibrl.core import persistence, state_io
from ibrl.core.errors import ChainFormatError
from ibrl.core.state_io import StateError, decode, encode
from ibrl.experiment import checkpoint as ckpt
from tests.helpers import on_recording_kernels, same


def round_trip(tree):
    doc, arrays = encode(tree)
    text = json.dumps(doc, allow_nan=False)  # the document is strict JSON
    return decode(json.loads(text), arrays)


scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(allow_nan=True),
                    st.text(max_size=5), st.binary(max_size=5))
keys = st.one_of(st.integers(-5, 5), st.text(max_size=3), st.tuples(st.integers(0, 3), st.integers(0, 3)),
                 st.binary(max_size=3))
arrays = st.builds(lambda dtype, n, seed: np.random.default_rng(seed).integers(-100, 100, n).astype(dtype),
                   st.sampled_from(["int8", "int64", "float32", "float64", "bool", "uint16"]),
                   st.integers(0, 80), st.integers(0, 10))
trees = st.recursive(st.one_of(scalars, arrays), lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.tuples(inner, inner), st.dictionaries(keys, inner, max_size=4)), max_leaves=20)


@settings(max_examples=200, deadline=None)
@given(trees)
def test_any_tree_of_data_round_trips_bit_for_bit(tree):
    assert same(round_trip(tree), tree)


def test_every_kind_round_trips_with_sharing_and_cycles():
    gen = np.random.default_rng(7)
    gen.random()
    big = np.arange(1000.0)
    tree = {"nan": math.nan, "-0": -0.0, "inf": -math.inf, "big": big, "again": big, "view": big[10:20],
            "gen": gen, "set": {1, (2, 3)}, "frozen": frozenset({"a"}), "deque": collections.deque([1, 2], maxlen=3),
            "f32": np.float32(1.25), "i8": np.int8(-3), "dtype": np.dtype("uint16"),
            "pyarray": array.array("i", [1, -2, 3]), "bytearray": bytearray(b"\x00\xff"), (1, "k"): b"\x00",
            "$": "a key that looks like a tag"}
    tree["self"] = tree
    back = round_trip(tree)
    assert same({k: v for k, v in back.items() if k != "self"}, {k: v for k, v in tree.items() if k != "self"})
    assert back["self"] is back and back["again"] is back["big"]
    assert back["deque"].maxlen == 3 and back["gen"].random() == gen.random()


def test_a_value_a_state_file_cannot_hold_is_named_by_its_path():
    with pytest.raises(StateError, match=r"state\.env\.lock: a _thread\.lock cannot go into a state file"):
        encode({"env": {"lock": threading.Lock()}})
    with pytest.raises(StateError, match=r"state\[0\]: numpy arrays of dtype object"):
        encode([np.array([object()])])
    with pytest.raises(StateError, match=r"state\.f: .* cannot go into a state file"):
        encode({"f": len})


# ------------------------------------------------------------------ safe loading
MARKER_SUFFIX = "pwned"


class Exploit:
    """Unpickling this runs a shell command that creates a marker file."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (os.system, (f"touch {shlex.quote(self.path)}",))


def forged_files(tmp_path, kind: str):
    """Valid containers (magic, header, checksum) whose payloads would run code if unpickled."""
    marker = tmp_path / MARKER_SUFFIX
    evil = pickle.dumps(Exploit(marker))
    files = {}
    files["v1 pickle"] = tmp_path / "v1.bin"
    persistence.write_container(files["v1 pickle"], kind, 1, evil, {"step": 1})
    files["v2 pickle"] = tmp_path / "v2.bin"
    persistence.write_container(files["v2 pickle"], kind, persistence.CHECKPOINT_FORMAT_VERSION, evil, {"step": 1})
    buf = io.BytesIO()  # an .npz whose member is a pickled object array
    np.savez(buf, __document__=np.frombuffer(b'{"$":"array","npz":"a0"}', dtype=np.uint8),
             a0=np.array([Exploit(marker)], dtype=object))
    files["object array"] = tmp_path / "npz.bin"
    persistence.write_container(files["object array"], kind, persistence.CHECKPOINT_FORMAT_VERSION, buf.getvalue())
    doc = {"$": "object", "class": "ibrl_evil_plugin.Evil", "id": 0, "state": {"$": "dict", "id": 1, "map": {}}}
    buf = io.BytesIO()
    np.savez(buf, __document__=np.frombuffer(json.dumps(doc).encode(), dtype=np.uint8))
    files["foreign class"] = tmp_path / "class.bin"
    persistence.write_container(files["foreign class"], kind, persistence.CHECKPOINT_FORMAT_VERSION, buf.getvalue())
    doc = {"$": "object", "class": "posix.system", "id": 0, "state": {"$": "dict", "id": 1, "map": {}}}
    buf = io.BytesIO()
    np.savez(buf, __document__=np.frombuffer(json.dumps(doc).encode(), dtype=np.uint8))
    files["builtin function"] = tmp_path / "system.bin"
    persistence.write_container(files["builtin function"], kind, persistence.CHECKPOINT_FORMAT_VERSION,
                                buf.getvalue())
    return marker, files


REFUSALS = {
    "v1 pickle": "was written by an older ibrl (format version 1, a pickle) and cannot be loaded safely",
    "v2 pickle": "payload is not a valid state archive",
    "object array": "payload is not a valid state archive",
    "foreign class": "refused to build a 'ibrl_evil_plugin.Evil'",
    "builtin function": "refused to build a 'posix.system'",
}


@pytest.mark.parametrize("loader", ["load_checkpoint", "load_run", "ibrl.load_agent", "BaseAgent.load"])
def test_a_file_whose_payload_would_run_code_is_refused_and_nothing_runs(tmp_path, loader):
    kind = ckpt.KIND if loader in ("load_checkpoint", "load_run") else AGENT_KIND
    marker, files = forged_files(tmp_path, kind)
    for what, path in files.items():
        if loader == "load_run":
            run_dir = tmp_path / what.replace(" ", "_")
            run_dir.mkdir()
            (run_dir / ckpt.FILENAME).write_bytes(path.read_bytes())
            path, call = run_dir / ckpt.FILENAME, lambda: ibrl.load_run(run_dir)
        elif loader == "load_checkpoint":
            call = lambda: ckpt.load_checkpoint(path)  # noqa: E731
        elif loader == "ibrl.load_agent":
            call = lambda: ibrl.load_agent(path)  # noqa: E731
        else:
            call = lambda: BaseAgent.load(path)  # noqa: E731
        with pytest.raises(ChainFormatError) as info:
            call()
        message = str(info.value)
        assert message.startswith(f"{path}: ") and REFUSALS[what] in message, (what, message)
        assert "\n" not in message
        assert not marker.exists(), f"{what}: code from the file ran"
    assert "ibrl_evil_plugin" not in sys.modules  # a class outside the allow-list is never imported


def test_the_exploit_is_real(tmp_path):
    """The forged payload does run code when unpickled (so the refusals above are not vacuous)."""
    marker, _ = forged_files(tmp_path, AGENT_KIND)
    pickle.loads(pickle.dumps(Exploit(marker)))
    assert marker.exists()


def test_the_allow_list_admits_registered_components_and_decorated_classes_only():
    assert state_io.is_state_class(type(make_agent("nsm", gym.spaces.Discrete(3), gym.spaces.Discrete(2), seed=0)))
    assert state_io.is_state_class(gym.spaces.Box) and not state_io.is_state_class(threading.Thread)

    class Local:
        pass

    assert not state_io.is_state_class(Local)
    with pytest.raises(StateError, match="its class is not allow-listed"):
        encode(Local())
    state_io.state_class(Local)
    try:
        obj = Local()
        obj.x = [1, 2]
        assert round_trip(obj).x == [1, 2]
    finally:
        state_io._REGISTERED.pop(state_io._name(Local))


@pytest.mark.parametrize("document", [
    '{"$":"tuple","items":' * 5000 + "[]" + "}" * 5000,  # deeper than the decoder recurses
    "[" * 100_000 + "]" * 100_000,  # deeper than the JSON parser recurses
    '{"$":"object","class":"ibrl.agents.instance.InstanceAgent","state":[1]}',  # a state that is not a dict
    '{"$":"array","npz":"a9"}',  # a missing array
    '{"$":"generator","bit_generator":"PCG64","state":{"$":"dict","map":{"x":1}}}',
])
def test_a_malformed_document_is_refused_with_a_format_error(tmp_path, document):
    buf = io.BytesIO()
    np.savez(buf, __document__=np.frombuffer(document.encode(), dtype=np.uint8))
    path = tmp_path / "bad"
    persistence.write_container(path, "test", persistence.CHECKPOINT_FORMAT_VERSION, buf.getvalue())
    with pytest.raises(ChainFormatError, match=f"^{path}: "):
        persistence.load_state(path, kind="test")


# ------------------------------------------------------------ files written before, the allow-list's source

OLD_STATE = os.path.join(os.path.dirname(__file__), "data", "state_v2_c4d1e90.ckpt")


def test_a_state_file_written_before_loads_in_a_fresh_process_that_imported_only_core():
    """tests/data/state_v2_c4d1e90.ckpt was written by ibrl at commit c4d1e90, when core listed the allowed
    classes by name: nsm, wnnm, kernel, tabular_q, window_q and mfec agents after 12 Tiger steps, an
    InstanceAgent of hamming + wnnm_replay + NoveltyBonus + UniformMean, and an arbiter with the Khepera reflex.
    Now the allow-list is read from the registrations, which the file's own class names bring in."""
    code = f"""
import sys
from ibrl.core import persistence
tree, meta = persistence.load_state({OLD_STATE!r})
agents = tree["agents"]
print(sorted(agents), meta["written_by"])
print(type(agents["novelty"].policy).__name__, type(agents["novelty"].estimator).__name__,
      type(agents["novelty"].update).__name__, type(agents["kernel"].metric).__name__,
      type(tree["arbiter"].layers[0]).__name__, len(agents["nsm"].chain))
print("stepped", 0 <= agents["nsm"].step(0, 1.0, False, False) < 3)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "['kernel', 'mfec', 'novelty', 'nsm', 'tabular_q', 'window_q', 'wnnm'] ibrl 0.1.0 at c4d1e90"
    assert lines[1] == "NoveltyBonus UniformMean WNNMReplayUpdate RBFMetric ReflexAvoidance 13"
    assert lines[2] == "stepped True"


def test_the_allow_list_is_the_registrations():
    """Every class registered in any registry may go into a state file, and core names none of them."""
    import ibrl.agents  # noqa: F401
    import ibrl.envs  # noqa: F401
    import ibrl.metrics  # noqa: F401
    from ibrl.core.registry import REGISTRIES

    names = set(state_io.allowed_classes())
    for group, registry in REGISTRIES.items():
        for name in registry.builtin_names():
            obj = registry.get(name)
            if isinstance(obj, type):
                assert state_io.is_state_class(obj), f"{group} {name}: {obj} is registered but not allowed"
                assert state_io._name(obj) in names
    assert "ibrl.agents.exploration.NoveltyBonus" in names  # once missing from the presets' policy table
    core_names = {n for n in state_io.CORE_CLASSES + state_io.FOREIGN_CLASSES}
    assert all(n.startswith(("ibrl.core.", "gymnasium.")) for n in core_names)


def test_a_registered_plugin_class_is_allowed_and_an_unregistered_one_is_not():
    from ibrl.core.registry import POLICIES
    from ibrl.agents.policies import EpsilonGreedy

    class PluginPolicy(EpsilonGreedy):
        pass

    PluginPolicy.__module__ = __name__
    assert not state_io.is_state_class(PluginPolicy)
    POLICIES.register("test_state_io_policy", PluginPolicy)
    try:
        assert state_io.is_state_class(PluginPolicy)
    finally:
        POLICIES._items.pop("test_state_io_policy")
    assert not state_io.is_state_class(PluginPolicy)


def test_an_unregistered_class_of_an_ibrl_module_is_refused_though_its_module_may_be_imported(tmp_path):
    """A name inside ibrl brings in its module (ibrl's own code, which registers what it defines); a class that
    module does not register is still refused."""
    document = '{"$":"object","class":"ibrl.experiment.callbacks.CallbackList","state":{"$":"dict","map":{}}}'
    buf = io.BytesIO()
    np.savez(buf, __document__=np.frombuffer(document.encode(), dtype=np.uint8))
    path = tmp_path / "unregistered"
    persistence.write_container(path, "test", persistence.CHECKPOINT_FORMAT_VERSION, buf.getvalue())
    with pytest.raises(ChainFormatError, match="refused to build a 'ibrl.experiment.callbacks.CallbackList'"):
        persistence.load_state(path, kind="test")


def test_a_name_in_a_dunder_module_of_ibrl_imports_nothing(tmp_path):
    """``ibrl.__main__`` is the ``ibrl`` command: a file naming a class in it must not import it."""
    already = "ibrl.__main__" in sys.modules
    with pytest.raises(ChainFormatError, match="refused to build a 'ibrl.__main__.main'"):
        decode({"$": "object", "class": "ibrl.__main__.main", "state": None}, {}, where="forged")
    assert already or "ibrl.__main__" not in sys.modules


# ------------------------------------------------------------ agents saved before bound states

def _old_file_helpers():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_state_v3", os.path.join(os.path.dirname(__file__), "data",
                                                                              "make_state_v3.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_agents_saved_before_bound_states_load_into_bound_states_and_go_on_exactly(request):
    """tests/data/state_v3_769be7c.ckpt was written at 769be7c, when a metric held its running state in its own
    attributes (dense path, top-K index, evicting chains, wnnm's packed features, the kernel metrics' indexes).
    Loading moves that state into the agent's bound state, and each agent continues with the actions and Q
    values it gave then (tests/data/make_state_v3.py wrote them)."""
    if not on_recording_kernels(request):  # the values were recorded on other CPUs' kernels
        return
    import json

    from ibrl.metrics import HistoryState

    helpers = _old_file_helpers()
    tree, meta = persistence.load_state(os.path.join(os.path.dirname(__file__), "data", "state_v3_769be7c.ckpt"))
    with open(os.path.join(os.path.dirname(__file__), "data", "state_v3_769be7c.json")) as f:
        expected = json.load(f)
    assert sorted(tree["agents"]) == sorted(expected) == sorted(helpers.CASES)
    for case, agent in tree["agents"].items():
        state = agent.metric_state
        assert isinstance(state, HistoryState) and agent.chain.bound_states == [state], case
        assert not any(name in vars(agent.metric) for name in ("_uid", "_t", "_index", "_top_k_state")), case
        if "top-K" in case:
            assert state.top is not None, case  # the suffix index came over, not rebuilt
        elif case == "nsm evicting":  # taken over, not replayed: a replay of the 60 held instances would have just swept
            assert state.scratch.since_sweep == (len(agent.chain) + agent.chain.start) % 60 != 0
        got = helpers.drive(agent, helpers.observations(helpers.CASES[case][1], 120, 3), seed=5, record=True)
        assert got == expected[case], case



def test_window_agents_saved_while_their_state_ran_a_private_metric_copy_go_on_exactly(request):
    """tests/data/state_v4_54a291f.ckpt was written at 54a291f, when window_rbf's bound state ran a private copy of
    the metric holding the window embedding, points and radius index (tests/data/make_state_v4.py). Loading moves
    them into the bound state's scratch, and each agent continues with the actions and Q values it gave then."""
    if not on_recording_kernels(request):  # the values were recorded on other CPUs' kernels
        return
    import json

    from ibrl.metrics.window_kernel import WindowScratch

    helpers = _old_file_helpers()
    tree, _ = persistence.load_state(os.path.join(os.path.dirname(__file__), "data", "state_v4_54a291f.ckpt"))
    with open(os.path.join(os.path.dirname(__file__), "data", "state_v4_54a291f.json")) as f:
        expected = json.load(f)
    assert sorted(tree["agents"]) == sorted(expected) == ["window_rbf", "window_rbf evicting"]
    for case, agent in tree["agents"].items():
        state = agent.metric_state
        assert "worker" not in vars(state) and isinstance(state.scratch, WindowScratch), case
        assert state.scratch.index is not None, case  # taken over, not rebuilt
        assert not any(name.startswith("_") for name in vars(agent.metric)), case
        got = helpers.drive(agent, helpers.observations(helpers.BOX, 120, 3), seed=5, record=True)
        assert got == expected[case], case
