"""The documentation runs as printed: the tutorials' blocks marked runnable and the README's
quickstarts are run in a temporary folder; the docs keep their own rules (no internal issue
numbers, a README that fits on a screen, every API reference resolves).

A block marked runnable is a fenced block right after a line ``<!-- runnable -->`` (or
``<!-- runnable slow -->``) in ``docs/**/*.md`` (``docs/contributing-docs.md`` says how to write
one).  The blocks of one page run in order, with bash (``set -e``), in one fresh folder where
``liptorch/`` and ``tests/`` are the project's own, so ``liptorch/data/...`` and
``tests/data/...`` resolve as from the project folder, and ``liptorch`` is on ``PATH``.
"""
from __future__ import annotations

import ast
import importlib
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

DOCS = ROOT / "docs"
README = ROOT / "README.md"
MARKER = re.compile(r"^<!-- runnable( slow)? -->[ \t]*\n```(\w*)[^\n]*\n(.*?)^```", re.M | re.S)
LOOSE_MARKER = re.compile(r"^<!-- runnable", re.M)
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.M | re.S)
#: "issue 12", "issues 11–12", "Issue 13's": internal tracker numbers, which the docs never name
ISSUE_NUMBER = re.compile(r"\bissues?\s+\d+", re.I)
#: the public names the README's Python quickstart may use from ``import liptorch``
PUBLIC_API = ("LipConfig", "LipModel", "load_contours", "load_scan", "fit_speaker", "Speaker",
              "save_speaker", "load_speaker", "MotionModel", "load_motion", "LipAnimator", "speak",
              "render_video", "make_stimuli", "LiptorchError")
BLOCK_TIMEOUT_S = 1200


def doc_pages() -> list[Path]:
    return sorted(DOCS.rglob("*.md"))


def runnable_blocks(page: Path) -> list[tuple[bool, str, str]]:
    """``(slow, language, code)`` of every block marked runnable in ``page``, in order."""
    return [(bool(m.group(1)), m.group(2), m.group(3)) for m in MARKER.finditer(page.read_text())]


def pages_with_blocks() -> list:
    out = []
    for page in doc_pages():
        blocks = runnable_blocks(page)
        if blocks:
            slow = any(s for s, _, _ in blocks)
            out.append(pytest.param(page, id=str(page.relative_to(DOCS)),
                                    marks=[pytest.mark.slow] if slow else []))
    return out


def workdir(tmp_path: Path) -> Path:
    """A fresh folder that looks like the project folder to the commands: ``liptorch/`` and
    ``tests/`` are the project's own (read from, never written: every output goes elsewhere)."""
    d = tmp_path / "work"
    d.mkdir()
    for name in ("liptorch", "tests"):
        (d / name).symlink_to(ROOT / name, target_is_directory=True)
    return d


def run_env() -> dict:
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    env.setdefault("OMP_NUM_THREADS", "1")  # the blocks are small; no oversubscription under -n 2
    return env


def run_bash(code: str, cwd: Path, what: str) -> None:
    proc = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", code], cwd=cwd, env=run_env(),
                          capture_output=True, text=True, timeout=BLOCK_TIMEOUT_S)
    if proc.returncode != 0:
        pytest.fail(f"{what}: exit status {proc.returncode}\n--- stdout\n{proc.stdout[-3000:]}"
                    f"\n--- stderr\n{proc.stderr[-3000:]}")


def outputs(code: str) -> list[str]:
    """The ``-o PATH`` / ``--output PATH`` outputs a block's commands name."""
    words = shlex.split(code.replace("\\\n", " "), comments=True)
    return [words[i + 1] for i, w in enumerate(words[:-1]) if w in ("-o", "--output")]


def run_block(code: str, cwd: Path, what: str) -> None:
    run_bash(code, cwd, what)
    missing = [o for o in outputs(code) if not (cwd / o).exists()]
    assert not missing, f"{what}: exit status 0 but no {', '.join(missing)}"


def readme_blocks() -> tuple[str, str]:
    """The README's command-line quickstart (the bash block) and Python quickstart."""
    blocks = [(m.group(1), m.group(2)) for m in FENCE.finditer(README.read_text())]
    bash = [c for lang, c in blocks if lang == "bash"]
    python = [c for lang, c in blocks if lang == "python"]
    assert len(bash) == 1 and len(python) == 1, "README: expected one bash and one python block"
    return bash[0], python[0]


def missing_api(code: str) -> list[str]:
    """The ``liptorch.X`` names and ``from liptorch.m import X`` imports of ``code`` that this
    liptorch does not provide."""
    import liptorch

    missing = []
    for node in ast.walk(ast.parse(code)):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id == "liptorch" and not hasattr(liptorch, node.attr)):
            missing.append(f"liptorch.{node.attr}")
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("liptorch"):
            mod = importlib.import_module(node.module)
            missing += [f"{node.module}.{a.name}" for a in node.names if not hasattr(mod, a.name)]
    return sorted(set(missing))


# ------------------------------------------------------------------------------- fast checks
def test_every_runnable_marker_opens_a_block():
    for page in doc_pages():
        text = page.read_text()
        assert len(LOOSE_MARKER.findall(text)) == len(MARKER.findall(text)), (
            f"{page.relative_to(ROOT)}: a <!-- runnable --> line not followed by a fenced block")
    pages = {p.values[0].relative_to(DOCS).as_posix() for p in pages_with_blocks()}
    assert {"tutorials/cli.md", "tutorials/transcript.md", "tutorials/live-link.md"} <= pages


def test_marker_and_outputs_parsing():
    page = "x\n<!-- runnable slow -->\n```bash\nliptorch a -o x.npz \\\n  --flag  # -o no.npz\n```\n"
    m = MARKER.search(page)
    assert m and m.group(1) and m.group(2) == "bash"
    assert outputs(m.group(3)) == ["x.npz"]
    assert not MARKER.search("<!-- runnable -->\n\ntext\n```bash\nls\n```\n")  # must be adjacent


def test_no_internal_issue_numbers():
    for page in [README, *doc_pages()]:
        hits = ISSUE_NUMBER.findall(page.read_text())
        assert not hits, f"{page.relative_to(ROOT)} names internal issues: {hits}"


def test_readme_fits_on_a_screen():
    text = README.read_text()
    assert len(text.splitlines()) <= 200
    for must in ("make demo", "make test", "Kuratate", "docs/", "renders/"):
        assert must in text, must
    _, python = readme_blocks()
    compile(python, "README.md python quickstart", "exec")
    used = {n.attr for n in ast.walk(ast.parse(python))
            if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id == "liptorch"}
    assert used and used <= set(PUBLIC_API), f"README uses non-public names: {used - set(PUBLIC_API)}"
    assert not missing_api(python), f"README uses names liptorch lacks: {missing_api(python)}"


def test_api_reference_identifiers_exist():
    """Every ``::: liptorch.x.y`` of the reference pages is a module (or a name in one) of the
    source tree (found statically, as mkdocstrings finds them)."""
    refs = [(p, m.group(1)) for p in doc_pages()
            for m in re.finditer(r"^::: (\S+)", p.read_text(), re.M)]
    assert refs
    for page, ident in refs:
        parts = ident.split(".")
        base = ROOT.joinpath(*parts)
        if base.with_suffix(".py").is_file() or (base / "__init__.py").is_file():
            continue
        parent = ROOT.joinpath(*parts[:-1])
        src = parent.with_suffix(".py") if parent.with_suffix(".py").is_file() else parent / "__init__.py"
        assert src.is_file() and re.search(rf"^(class|def) {parts[-1]}\b|^{parts[-1]}\s*[:=]",
                                           src.read_text(), re.M), f"{page.name}: {ident}"


# --------------------------------------------------------------------- the blocks themselves
@pytest.mark.parametrize("page", pages_with_blocks())
def test_runnable_blocks_run_as_printed(page, tmp_path):
    cwd = workdir(tmp_path)
    for i, (_, lang, code) in enumerate(runnable_blocks(page)):
        assert lang in ("bash", "sh", ""), f"{page.name} block {i}: runnable blocks are shell"
        run_block(code, cwd, f"{page.relative_to(ROOT)} block {i}")


@pytest.mark.slow
def test_readme_quickstarts_run_as_printed(tmp_path):
    bash, python = readme_blocks()
    cwd = workdir(tmp_path)
    run_block(bash, cwd, "README command-line quickstart")
    script = cwd / "quickstart.py"
    script.write_text(python)
    proc = subprocess.run([sys.executable, script.name], cwd=cwd, env=run_env(),
                          capture_output=True, text=True, timeout=BLOCK_TIMEOUT_S)
    assert proc.returncode == 0, f"README Python quickstart:\n{proc.stderr[-3000:]}"
    assert "closures sealed" in proc.stdout
    assert (cwd / "my_speaker.pt").is_file() and (cwd / "pop_python.mp4").is_file()
