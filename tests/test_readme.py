"""The README's set-up commands and quick start are what CI and users run."""
import os
import re
import shlex

ROOT = os.path.join(os.path.dirname(__file__), os.pardir)


def _readme():
    with open(os.path.join(ROOT, "README.md")) as fh:
        return fh.read()


def test_readme_opens_with_the_two_setup_commands_and_ci_runs_the_second():
    text = _readme()
    first_block = re.search(r"```bash\n(.*?)```", text, re.S)
    assert first_block and text.index("```bash") < text.index("\n## "), "the set-up commands come first"
    commands = [line for line in first_block.group(1).splitlines() if line.strip()]
    assert len(commands) == 2
    main_job, test_cmd = commands
    assert "torch==2.13.0" in main_job and "torch==2.13.0" in test_cmd  # never a CUDA torch build
    assert "promp-gym train" in main_job and "promp-gym evaluate" in main_job
    with open(os.path.join(ROOT, ".ci", "run")) as fh:
        ci_lines = [line for line in fh.read().splitlines() if line.strip() and not line.startswith(("#", "set ", "cd "))]
    assert [shlex.split(line) for line in ci_lines] == [shlex.split(test_cmd)]


def test_quick_start_runs(tmp_path, monkeypatch):
    code = re.search(r"## Quick start\n\n```python\n(.*?)```", _readme(), re.S).group(1)
    shipped = os.path.abspath(os.path.join(ROOT, "policies", "ViaPoint-v0.npz"))
    code = code.replace('"policies/ViaPoint-v0.npz"', repr(shipped))
    monkeypatch.chdir(tmp_path)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")      # what a user copying it sees: no warning
        exec(compile(code, "README.md", "exec"), {})
    assert (tmp_path / "my_policy.npz").exists()


def test_every_result_file_the_readme_cites_is_shipped():
    """Each `--json scripts/results/X.json` of the README's commands is in the repository and is JSON
    (two of them were missing: the numbers had no file behind them).  A path with a loop variable
    (`seed$S.json` in `for S in A B; do ...`) stands for one file per value of the loop."""
    import json

    text = _readme()
    cited = sorted(set(re.findall(r"--json\s+(scripts/results/[\w./$-]+\.json)", text)))
    assert len(cited) >= 10, cited
    paths = []
    for rel in cited:
        names = set(re.findall(r"\$(\w+)", rel))
        if not names:
            paths.append(rel)
            continue
        assert len(names) == 1, rel
        name, = names
        loop = rf"for {name} in ([^;]+); do(?:(?!done).)*?{re.escape(rel)}"
        loops = [m.split() for m in re.findall(loop, text, re.S)]
        assert loops, f"README cites {rel} outside a `for {name} in ...` loop"
        paths += [rel.replace(f"${name}", v) for v in loops[0]]
    for rel in paths:
        path = os.path.join(ROOT, rel)
        assert os.path.isfile(path), f"README cites {rel}, which is not in the repository"
        with open(path) as fh:
            json.load(fh)
