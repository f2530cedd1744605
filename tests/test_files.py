"""promp_gym.files: every file is written whole or not at all."""
import json
import os

import numpy as np
import pytest

from promp_gym.files import atomic_imsave, atomic_save_npz, atomic_savefig, atomic_write, atomic_write_json


def _left(folder):
    return sorted(os.listdir(folder))


def test_a_failed_write_leaves_the_previous_file_and_no_temporary(tmp_path):
    path = tmp_path / "r.json"
    atomic_write_json(path, {"a": 1})

    def half_then_fail(fh):
        fh.write(b'{"a": ')
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(path, half_then_fail)
    assert json.loads(path.read_text()) == {"a": 1} and _left(tmp_path) == ["r.json"]
    # an object JSON cannot hold is refused before any file is opened
    with pytest.raises(TypeError):
        atomic_write_json(path, {"a": object()})
    assert json.loads(path.read_text()) == {"a": 1} and _left(tmp_path) == ["r.json"]


def test_the_writers_make_their_folder_and_the_formats_of_their_extensions(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    atomic_save_npz(tmp_path / "a" / "x.npz", {"w": np.arange(3.0)})
    with np.load(tmp_path / "a" / "x.npz") as f:
        np.testing.assert_array_equal(f["w"], np.arange(3.0))
    atomic_write_json(tmp_path / "b" / "x.json", [1, 2], indent=None)
    assert (tmp_path / "b" / "x.json").read_text() == "[1, 2]"
    fig = plt.figure()
    atomic_savefig(fig, tmp_path / "f.pdf")
    atomic_savefig(fig, tmp_path / "f.png")
    plt.close(fig)
    atomic_imsave(tmp_path / "i.png", np.zeros((4, 4, 3)))
    assert (tmp_path / "f.pdf").read_bytes()[:4] == b"%PDF"
    assert (tmp_path / "f.png").read_bytes()[:4] == (tmp_path / "i.png").read_bytes()[:4] == b"\x89PNG"
    assert _left(tmp_path) == ["a", "b", "f.pdf", "f.png", "i.png"]
    # written with the permissions a plain open() gives, not mkstemp's 0600
    umask = os.umask(0)
    os.umask(umask)
    assert os.stat(tmp_path / "f.png").st_mode & 0o777 == 0o666 & ~umask


def _break_npy_header(src, dst):
    """Remove the ``)`` that closes ``'shape': (`` in the ``.npy`` header of the archive's largest member."""
    import zipfile

    raw = bytearray(open(src, "rb").read())
    with zipfile.ZipFile(src) as z:
        info = max(z.infolist(), key=lambda i: i.file_size)
    i = raw.index(b"'shape': (", info.header_offset) + 10
    raw[raw.index(b")", i)] = ord(" ")
    open(dst, "wb").write(raw)


def _unknown_compression(src, dst):
    """Set the compression method of the first central-directory entry to 99."""
    import struct

    raw = bytearray(open(src, "rb").read())
    i = raw.index(b"PK\x01\x02")
    raw[i + 10:i + 12] = struct.pack("<H", 99)
    open(dst, "wb").write(raw)


@pytest.mark.parametrize("damage", [_break_npy_header, _unknown_compression])
def test_the_loaders_name_a_damaged_archive_whatever_numpy_or_zipfile_raise(tmp_path, damage):
    """A byte flip in a member's ``.npy`` header (one flip in BoxPushing-v1.npz did it) raised numpy's
    ``tokenize.TokenError``, an unknown compression method zipfile's ``NotImplementedError``, from all
    three loaders; each gives its ``ValueError`` naming the file now."""
    import promp_gym
    from promp_gym.demonstrations import DemonstrationSet
    from promp_gym.policy import ProMPPolicy
    from promp_gym.rl.checkpoint import load_state, save_state

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    demos, ckpt = str(tmp_path / "d.npz"), str(tmp_path / "c.npz")
    promp_gym.collect_demonstrations("promp_gym/ViaPoint-v0", n=1, seed=0).save(demos)
    save_state(ckpt, {"x": np.zeros((50, 50))})      # a member larger than the header's CRC-checked first bytes
    for src, load, word in ((os.path.join(root, "policies", "ViaPoint-v0.npz"), ProMPPolicy.load, "policy file"),
                            (demos, DemonstrationSet.load, "demonstrations"), (ckpt, load_state, "checkpoint")):
        bad = str(tmp_path / "bad.npz")
        damage(src, bad)
        with pytest.raises(ValueError, match=rf"cannot read {word} .*bad\.npz"):
            load(bad)


def test_a_write_through_a_symbolic_link_replaces_its_target(tmp_path):
    """The rename replaced the link itself by a regular file and left the target with the old content
    (open() writes through); a bytes path failed inside mkstemp; a folder as the target named the
    temporary file instead of the folder."""
    target, link = tmp_path / "target.json", tmp_path / "link.json"
    atomic_write_json(target, {"v": 1})
    os.symlink(target.name, link)
    atomic_write_json(link, {"v": 2})
    assert os.path.islink(link) and json.loads(target.read_text()) == {"v": 2}
    atomic_write_json(os.fsencode(str(tmp_path / "bytes.json")), {"v": 3})
    assert json.loads((tmp_path / "bytes.json").read_text()) == {"v": 3}
    (tmp_path / "folder.json").mkdir()
    with pytest.raises(IsADirectoryError, match=r"folder\.json.*it is a folder"):
        atomic_write_json(tmp_path / "folder.json", {"v": 4})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bytes.json", "folder.json", "link.json", "target.json"]


def test_a_replaced_file_keeps_its_permissions(tmp_path):
    """Rewriting a file the user had made private (0600) made it readable by everyone (0666 less the umask)."""
    path = tmp_path / "r.json"
    atomic_write_json(path, {"a": 1})
    os.chmod(path, 0o600)
    atomic_write_json(path, {"a": 2})
    assert os.stat(path).st_mode & 0o777 == 0o600 and json.loads(path.read_text()) == {"a": 2}


def test_an_image_gets_the_format_of_its_extension_in_any_case(tmp_path):
    """``render --out frame.JPG`` failed inside matplotlib, and ``frame.jpg`` held a PNG."""
    atomic_imsave(tmp_path / "a.JPG", np.zeros((4, 4, 3)))
    atomic_imsave(tmp_path / "b.jpg", np.zeros((4, 4, 3)))
    assert (tmp_path / "a.JPG").read_bytes()[:3] == (tmp_path / "b.jpg").read_bytes()[:3] == b"\xff\xd8\xff"


def test_a_header_number_of_zero_is_refused(tmp_path):
    """A policy file storing duration = 0 or n_dof = 0 loaded as if it were sound."""
    from promp_gym.files import header_number

    for key, integer, value in (("duration", False, 0.0), ("n_dof", True, 0)):
        with pytest.raises(ValueError, match=rf"stores {key} = 0"):
            header_number("p.npz", "policy file", {key: value}, key, integer)
