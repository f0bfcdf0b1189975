"""benchmarks/_report.py: a benchmark's section of docs/benchmarks.md and nothing else changes."""

import argparse
import fcntl
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

_ROOT = Path(__file__).resolve().parents[1]


def _load():
    spec = importlib.util.spec_from_file_location("_report", _ROOT / "benchmarks" / "_report.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["_report"] = module
    spec.loader.exec_module(module)
    return module


R = _load()

DOC = (
    "# Benchmarks\r\n\r\nBy hand: kept  exactly.\n\n"
    "<!-- bench:bench_a:begin -->\n## bench_a\n\nold a\n<!-- bench:bench_a:end -->\n"
    "\nbetween, by hand\n\n"
    "<!-- bench:bench_b:begin -->\n## bench_b\n\nold b\n<!-- bench:bench_b:end -->\ntail"
)


def test_only_the_named_section_changes_and_its_markers_stay():
    new = R.replace_section(DOC, "bench_a", "## bench_a\n\nnew a")
    begin, end = "<!-- bench:bench_a:begin -->", "<!-- bench:bench_a:end -->"
    head, rest = DOC.split(begin)
    _, tail = rest.split(end)
    assert new == f"{head}{begin}\n## bench_a\n\nnew a\n{end}{tail}"
    assert "old b" in new and "old a" not in new
    assert new.count(begin) == 1 and new.count(end) == 1
    assert R.check_markers(new).keys() == {"bench_a", "bench_b"}


def test_a_missing_section_is_appended_and_a_missing_file_created(tmp_path):
    new = R.replace_section(DOC, "bench_c", "## bench_c\n\nc")
    assert new.startswith(DOC)
    assert new[len(DOC) :] == (
        "\n\n<!-- bench:bench_c:begin -->\n## bench_c\n\nc\n<!-- bench:bench_c:end -->\n"
    )
    path = tmp_path / "benchmarks.md"
    R.write_section(path, "bench_c", "## bench_c\n\nc")
    assert (
        path.read_text()
        == "<!-- bench:bench_c:begin -->\n## bench_c\n\nc\n<!-- bench:bench_c:end -->\n"
    )


@pytest.mark.parametrize(
    "text, named",
    [
        ("a\n<!-- bench:bench_a:begin -->\nhalf a section\n", "bench:bench_a:begin"),
        ("<!-- bench:bench_a:end -->\n", "bench:bench_a:end"),
        (
            "<!-- bench:bench_a:begin -->\n<!-- bench:bench_b:begin -->\n"
            "<!-- bench:bench_b:end -->\n<!-- bench:bench_a:end -->\n",
            "bench:bench_b:begin",
        ),
        (DOC + "\n<!-- bench:bench_a:begin -->\n<!-- bench:bench_a:end -->\n", "a second"),
    ],
)
def test_a_malformed_file_is_refused_and_left_as_it_is(tmp_path, text, named):
    path = tmp_path / "benchmarks.md"
    path.write_bytes(text.encode())
    with pytest.raises(R.DocsFileError, match=re.escape(named)) as error:
        R.write_section(path, "bench_a", "## bench_a\n\nnew")
    assert str(error.value).startswith(f"{path}: line ") and "\n" not in str(error.value)
    with pytest.raises(R.DocsFileError):
        R.check_writable(path)
    assert path.read_bytes() == text.encode()
    assert os.listdir(tmp_path) == ["benchmarks.md"]  # no temporary file left behind


def test_the_file_is_replaced_atomically_and_the_rest_kept_byte_for_byte(tmp_path):
    path = tmp_path / "benchmarks.md"
    path.write_bytes(DOC.encode())
    path.chmod(0o640)
    inode = path.stat().st_ino
    R.write_section(path, "bench_b", "## bench_b\n\nnew b")
    data = path.read_bytes()
    assert data.startswith(DOC.split("<!-- bench:bench_b:begin -->")[0].encode())
    assert data.endswith(b"<!-- bench:bench_b:end -->\ntail")
    assert b"\r\n" in data  # no newline translation
    assert path.stat().st_ino != inode  # a new file moved into place, not rewritten in place
    assert path.stat().st_mode & 0o777 == 0o640
    assert os.listdir(tmp_path) == ["benchmarks.md"]


def test_a_body_holding_a_marker_or_a_name_no_marker_can_hold_is_refused():
    with pytest.raises(R.DocsFileError, match="marker"):
        R.replace_section(DOC, "bench_a", "<!-- bench:bench_b:end -->")
    with pytest.raises(R.DocsFileError, match="section name: got 'bench a'"):
        R.replace_section(DOC, "bench a", "x")


def test_a_writer_waits_for_the_lock_with_a_deadline(tmp_path):
    path = tmp_path / "benchmarks.md"
    fd = os.open(tmp_path, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        with pytest.raises(R.DocsFileError, match="lock"):
            R.write_section(path, "bench_a", "## bench_a", lock_timeout_s=0.0)
    finally:
        os.close(fd)
    assert not path.exists()


def test_the_machine_block_has_its_fields(tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nmodel name\t: Test CPU 9000\nflags\t\t: fpu\n")
    assert R.cpu_model(cpuinfo) == "Test CPU 9000"
    assert R.cpu_model(tmp_path / "missing")  # the platform's name, never empty
    code = R.code_state()
    assert code["hapticnav"] != "not installed" and code["drake"] != "not installed"
    assert code["numpy"] != "not installed" and code["opencv"] != "not installed"
    assert re.fullmatch(r"[0-9a-f]{4,40}", code["commit"])
    lines = R.provenance(
        "python benchmarks/bench_x.py --n 3",
        R.datetime(2026, 1, 2, 3, 4, tzinfo=R.UTC),
        75.0,
        (1.0, 2.0, 3.0),
        (4.0, 5.0, 6.0),
        dict(code, changed=["hapticnav/x.py"]),
        "Test CPU 9000",
        2,
    ).splitlines()
    assert lines[0] == "- command: `python benchmarks/bench_x.py --n 3`"
    assert lines[1] == "- date: 2026-01-02 03:04 UTC (took 1 min 15 s)"
    assert lines[2] == (
        "- machine: Test CPU 9000, 2 cores; load average (1 / 5 / 15 min) 1.00 / 2.00 / 3.00 "
        "at the start, 4.00 / 5.00 / 6.00 at the end"
    )
    assert lines[3].startswith(
        f"- code: hapticnav {code['hapticnav']}, drake {code['drake']}, numpy {code['numpy']}, "
        f"opencv-python-headless {code['opencv']}; "
    )
    assert lines[3].endswith(f"git revision {code['commit']}, local changes to `hapticnav/x.py`")


def test_the_commit_is_dirty_for_changed_code_not_for_the_docs_file_written(tmp_path):
    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "docs").mkdir()
    for name in ("code.py", "docs/benchmarks.md"):
        (tmp_path / name).write_text("v1\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "c")
    docs = tmp_path / "docs" / "benchmarks.md"
    docs.write_text("v2\n")
    (tmp_path / "untracked.py").write_text("x\n")
    assert R.code_state(exclude=[docs], root=tmp_path)["changed"] == []
    assert R.code_state(root=tmp_path)["changed"] == ["docs/benchmarks.md"]
    (tmp_path / "code.py").write_text("v2\n")
    state = R.code_state(exclude=[docs], root=tmp_path)
    assert state["changed"] == ["code.py"]
    assert re.fullmatch(r"[0-9a-f]{4,40}", state["commit"])
    assert R.code_state(root=tmp_path / "docs" / "missing")["commit"] is None


def test_a_run_writes_its_tables_and_the_command_it_was_given(tmp_path):
    path = tmp_path / "benchmarks.md"
    path.write_bytes(DOC.encode())
    printed = []
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=1)
    argv = ["--n", "3", "--write-docs", "--docs-file", str(path)]
    args, report = R.parse(parser, _ROOT / "benchmarks" / "bench_a.py", argv)
    report._out = printed.append
    assert args.n == 3
    table = report.table(["case", ("median ms", 10)], title="Cost | per frame")
    table._out = printed.append
    table.add("a|b", "1.5")
    report.note("(a note)")
    report.finish()
    text = path.read_bytes().decode()
    section = text.split("<!-- bench:bench_a:begin -->\n")[1].split("<!-- bench:bench_a:end -->")[0]
    assert section.startswith("## bench_a\n")
    assert (
        f"- command: `python benchmarks/bench_a.py --n 3 --write-docs --docs-file {path}`"
        in section
    )
    assert "**Cost | per frame**\n\n| case | median ms |\n|---|---|\n| a\\|b | 1.5 |" in section
    assert "(a note)" in section
    assert (
        text.split("<!-- bench:bench_a:begin -->")[0]
        == DOC.split("<!-- bench:bench_a:begin -->")[0]
    )
    assert "case" in printed[-4] or any(line.startswith("a|b ") for line in printed)
    assert printed[-1] == f"\nwrote section #bench_a of {path}"


def test_without_write_docs_nothing_is_written(tmp_path):
    path = tmp_path / "benchmarks.md"
    args, report = R.parse(argparse.ArgumentParser(), "bench_a.py", ["--docs-file", str(path)])
    report._out = lambda text: None
    report.note("x")
    report.finish()
    assert not path.exists()


def test_a_malformed_docs_file_is_a_usage_error_before_the_run(tmp_path, capsys):
    path = tmp_path / "benchmarks.md"
    path.write_text("<!-- bench:bench_a:begin -->\n")
    with pytest.raises(SystemExit) as exit_:
        R.parse(argparse.ArgumentParser(), "bench_a.py", ["--write-docs", "--docs-file", str(path)])
    assert exit_.value.code == 2
    assert "without <!-- bench:bench_a:end -->" in capsys.readouterr().err
    assert path.read_text() == "<!-- bench:bench_a:begin -->\n"


def test_the_shipped_docs_file_has_a_section_per_benchmark():
    names = {p.stem for p in (_ROOT / "benchmarks").glob("bench_*.py")}
    text = (_ROOT / "docs" / "benchmarks.md").read_text()
    spans = R.check_markers(text)
    assert set(spans) == names
    for name, (start, end) in spans.items():
        assert f"\n## {name}\n" in text[start:end]


def test_every_benchmark_reports_through_the_shared_module():
    for path in sorted((_ROOT / "benchmarks").glob("bench_*.py")):
        source = path.read_text()
        assert re.search(r"_report\.parse\(\w+, __file__", source), path.name
        assert "report.finish()" in source, path.name


def test_the_docs_index_links_every_section():
    text = (_ROOT / "docs" / "benchmarks.md").read_text()
    linked = set(re.findall(r"\[(bench_\w+)\]\(#(bench_\w+)\)", text))
    assert {a for a, b in linked if a == b} == set(R.check_markers(text))
