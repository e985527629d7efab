"""The README's Python works as written: every ```python block of README.md runs, in README
order and in one namespace, in a temporary directory; then the ``>>>`` session of the README is
run in that namespace as a doctest, so every value it shows (shapes, reference spaxel, mask
bit, counts, the printed array) must be what Python prints.

The blocks read files that the README's command-line examples make (``"m2d-map/maps.fits"``,
``"small/cube.fits"``, ...). The README is parsed for them: each directory a block reads is the
``--out`` of a README command (a line of a ```sh block, or a ``# velmap ...`` comment in a
```python block); those commands, and the ones making their inputs, run first, as written, in
README order, with the ``velmap`` binary of the tests (conftest.velmap_bin) first on the PATH.
The temporary directory looks like a clone: symlinks to the repository's top-level entries
(``python/tests/data/...`` and ``tests/data/...`` reachable), outputs written beside them.

On Python 3.11 ArviZ 1.x is not installable; its parts arviz-base and arviz-stats (the same
functions) are installed instead, and this test offers them as ``arviz`` to the README's
``import arviz as az``.
"""

import doctest
import os
import re
import shlex
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest

from conftest import REPO, velmap_bin

README = REPO / "README.md"


def fenced_blocks(text: str):
    """(language, first line number, lines) of every fenced block of `text`."""
    out, lang, start, body = [], None, 0, []
    for i, line in enumerate(text.splitlines(), 1):
        t = line.strip()
        if t.startswith("```"):
            if lang is None:
                lang, start, body = t[3:].strip(), i + 1, []
            else:
                out.append((lang, start, body))
                lang = None
            continue
        if lang is not None:
            body.append(line)
    return out


def strip_comment(line: str) -> str:
    return line.split(" #", 1)[0].strip()


def readme_commands(blocks):
    """The README's shell commands that write an --out directory, in README order, with the
    `# velmap ...` comments of the python blocks: [(line, text, out, words)]."""
    cmds = []
    for lang, start, body in blocks:
        for k, line in enumerate(body):
            if lang in ("sh", "bash", "shell"):
                text = strip_comment(line)
            elif lang == "python" and "# velmap " in line:
                text = strip_comment("velmap " + line.split("# velmap ", 1)[1])
            else:
                continue
            words = shlex.split(text) if text else []
            if words[:1] == ["velmap"] and "--out" in words:
                out = words[words.index("--out") + 1].rstrip("/")
                cmds.append((start + k, text, out, words))
    return cmds


def needed_commands(cmds, python_src: str):
    """The commands making the directories `python_src` reads, with those making their inputs."""
    by_out = {out: c for c in cmds for out in [c[2]]}
    want, todo = set(), set(re.findall(r"[\"']([\w.-]+)/[^\"']+[\"']", python_src))
    missing = {d for d in todo if d not in by_out}
    assert not missing, f"the README's Python reads {sorted(missing)}, which no README command makes"
    while todo:
        d = todo.pop()
        if d in want:
            continue
        want.add(d)
        # Inputs of the command: arguments whose first path component is another --out.
        for w in by_out[d][3][1:]:
            top = w.split("/", 1)[0]
            if top in by_out and top != d:
                todo.add(top)
    return [c for c in cmds if c[2] in want]


def clone_view(dest: Path, skip):
    for e in REPO.iterdir():
        if e.name == "target" or e.name.startswith(".") or e.name in skip:
            continue
        (dest / e.name).symlink_to(e)


def arviz_under_one_name(monkeypatch):
    """`arviz` as ArviZ 1.x, or on Python 3.11 a module of its parts (see the module docs)."""
    try:
        import arviz

        if int(arviz.__version__.split(".")[0]) >= 1:
            return
    except ImportError:
        pass
    import arviz_base
    import arviz_stats

    ns = types.ModuleType("arviz")
    for mod in (arviz_base, arviz_stats):
        for k in dir(mod):
            if not k.startswith("_"):
                setattr(ns, k, getattr(mod, k))
    monkeypatch.setitem(sys.modules, "arviz", ns)  # only for this test


def test_readme_python(tmp_path, monkeypatch):
    text = README.read_text()
    blocks = fenced_blocks(text)
    python = [(s, "\n".join(b)) for lang, s, b in blocks if lang == "python"]
    sessions = [(s, b) for lang, s, b in blocks if lang == "" and any(l.startswith(">>> ") for l in b)]
    assert len(python) >= 2 and len(sessions) == 1, (len(python), len(sessions))

    cmds = readme_commands(blocks)
    prep = needed_commands(cmds, "\n".join(src for _, src in python))
    # The README's blocks read the paper-2d mock, its map and fit, and the small mock.
    assert {c[2] for c in prep} >= {"m2d", "m2d-map", "m2d-fit", "small"}, prep

    clone_view(tmp_path, {c[2] for c in cmds})
    env = dict(os.environ, PATH=f"{Path(velmap_bin()).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    for line, cmd, _, _ in prep:
        t0 = time.monotonic()
        r = subprocess.run(["bash", "-c", cmd], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
        print(f"README.md:{line}: {time.monotonic() - t0:6.1f} s  {cmd}")
        assert r.returncode == 0, f"README.md:{line}: `{cmd}` exit {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"

    arviz_under_one_name(monkeypatch)
    monkeypatch.chdir(tmp_path)
    ns = {"__name__": "__readme__"}
    for start, src in python:
        t0 = time.monotonic()
        exec(compile(src, f"README.md:{start}", "exec"), ns)
        print(f"README.md:{start}: {time.monotonic() - t0:6.1f} s  python block")

    # What the blocks computed, beyond "it ran": the DAP-style reading gives finite velocities.
    import numpy as np

    assert ns["vel"].shape == ns["mean"].shape == (74, 74)
    assert np.isfinite(ns["cz"][ns["mask"] == 0]).sum() > 2000

    start, body = sessions[0]
    session = "\n".join(body) + "\n"
    test = doctest.DocTestParser().get_doctest(session, ns, "README session", str(README), start - 1)
    assert len(test.examples) >= 2
    runner = doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE)
    out = []
    runner.run(test, out=out.append, clear_globs=False)
    assert runner.failures == 0, "the README's >>> session prints something else:\n" + "".join(out)
