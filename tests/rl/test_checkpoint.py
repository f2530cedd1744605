"""Pickle-free atomic checkpoints."""
import numpy as np
import pytest

from promp_gym.rl.checkpoint import load_state, save_state


def test_round_trip_of_nested_state_with_generator_state(tmp_path):
    rng = np.random.default_rng(5)
    rng.standard_normal(3)
    state = {"mean": np.arange(4.0), "nested": {"cov": np.eye(3), "list": [1, 2.5, "x", None, np.int64(7)]},
             "rng": rng.bit_generator.state, "curve": [{"episodes": 10, "eval_success": None}]}
    save_state(str(tmp_path / "c.npz"), state)
    back = load_state(str(tmp_path / "c.npz"))
    np.testing.assert_array_equal(back["mean"], state["mean"])
    np.testing.assert_array_equal(back["nested"]["cov"], np.eye(3))
    assert back["nested"]["list"] == [1, 2.5, "x", None, 7]
    again = np.random.default_rng()
    again.bit_generator.state = back["rng"]
    np.testing.assert_array_equal(again.standard_normal(4), rng.standard_normal(4))
    assert back["curve"] == state["curve"]


def test_bad_files_and_unstorable_objects(tmp_path):
    path = tmp_path / "c.npz"
    save_state(str(path), {"a": np.zeros(3)})
    raw = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="truncated"):
        load_state(str(tmp_path / "cut.npz"))
    np.savez(tmp_path / "other.npz", state=np.array('{"format": "x"}'))
    with pytest.raises(ValueError, match="not a promp-gym checkpoint"):
        load_state(str(tmp_path / "other.npz"))
    # a text file: numpy's message ("pickled (object) data ... load it unsafely") invited allow_pickle
    (tmp_path / "garbage.npz").write_text("garbage\n")
    with pytest.raises(ValueError, match=r"garbage.npz: not a promp-gym checkpoint \(it is not an npz archive"):
        load_state(str(tmp_path / "garbage.npz"))
    np.save(tmp_path / "array.npy", np.zeros(3))
    with pytest.raises(ValueError, match="not an npz archive"):
        load_state(str(tmp_path / "array.npy"))
    with pytest.raises(TypeError, match="without pickle"):
        save_state(str(path), {"f": object()})
    # an object array was pickled by np.savez and replaced the good file with one load_state cannot read
    with pytest.raises(TypeError, match="cannot store an object array at /x without pickle"):
        save_state(str(path), {"x": np.array([1, "a"], dtype=object)})
    # a dict of the reference's shape came back as the array it named
    with pytest.raises(TypeError, match="a dict whose only key is '__array__' \\(at /meta\\)"):
        save_state(str(path), {"meta": {"__array__": "a0"}, "w": np.arange(3.0)})
    assert load_state(str(path))["a"].shape == (3,)   # the failed saves left the old file


def test_a_file_of_another_format_is_refused_by_name(tmp_path):
    """An npz whose "state" entry is well-formed JSON of another format (or not a JSON object) is
    refused with a ValueError naming the file -- not read as a checkpoint (the other-format tree
    below would load silently) and not an AttributeError from inside the reader."""
    other = tmp_path / "other_format.npz"
    np.savez(other, state=np.array('{"format": "some-other-tool", "tree": {"iteration": 3}}'))
    with pytest.raises(ValueError, match=r"other_format\.npz is not a promp-gym checkpoint"):
        load_state(str(other))
    listed = tmp_path / "a_list.npz"
    np.savez(listed, state=np.array('[1, 2]'))
    with pytest.raises(ValueError, match=r"a_list\.npz is not a promp-gym checkpoint"):
        load_state(str(listed))
    # the right format, but a tree that is not a state dict: refine's resume met an AttributeError
    tree = tmp_path / "tree_list.npz"
    np.savez(tree, state=np.array('{"format": "promp-gym-checkpoint", "tree": [1, 2]}'))
    with pytest.raises(ValueError, match=r"tree_list\.npz is not a promp-gym checkpoint: it holds a list, not a "
                                         r"state dict"):
        load_state(str(tree))


def test_numpy_booleans_are_stored_as_booleans(tmp_path):
    """A numpy bool in the state (a flag made with ``np.all``) could not be saved: "cannot store bool"."""
    path = str(tmp_path / "c.npz")
    save_state(path, {"converged": np.bool_(True), "flags": [np.bool_(False)]})
    back = load_state(path)
    assert back == {"converged": True, "flags": [False]} and type(back["converged"]) is bool


def test_a_save_that_fails_midway_leaves_the_previous_checkpoint(tmp_path, monkeypatch):
    """A checkpoint write that failed after its first array (a full disk) left a truncated, unreadable file."""
    import numpy.lib.format as npy_format

    path = str(tmp_path / "c.npz")
    save_state(path, {"iteration": 1, "w": np.arange(3.0)})
    real, written = npy_format.write_array, []

    def failing(*args, **kwargs):
        written.append(1)
        if len(written) > 1:
            raise OSError("disk full")
        return real(*args, **kwargs)

    monkeypatch.setattr(npy_format, "write_array", failing)
    with pytest.raises(OSError, match="disk full"):
        save_state(path, {"iteration": 2, "w": np.arange(3.0), "v": np.ones(2)})
    monkeypatch.undo()
    state = load_state(path)
    assert state["iteration"] == 1 and sorted(state) == ["iteration", "w"]
    np.testing.assert_array_equal(state["w"], np.arange(3.0))
