"""A benchmark's section of ``docs/benchmarks.md``: its tables, with how and where they were made.

Every ``benchmarks/bench_*.py`` prints its tables to the console through :class:`Table` and,
with ``--write-docs``, replaces its own section of ``docs/benchmarks.md`` (``--docs-file``
names another file) with them::

    <!-- bench:bench_render:begin -->
    ## bench_render
    (the command, the date, the machine, the code, the tables)
    <!-- bench:bench_render:end -->

The section's name is the script's stem, so its anchor is ``#bench_render``. Only that section
changes: the rest of the file is kept byte for byte, a missing section is appended and a
missing file created. A file whose ``bench:`` markers do not pair up (a begin without its end,
a marker twice) is refused with the marker named, before the benchmark runs and again before
writing, never overwritten. The file is written whole to a temporary file beside it and moved
into place (``os.replace``), under a lock on its folder, so a reader or a second benchmark
never sees half of it.

A benchmark uses it as::

    parser = argparse.ArgumentParser(...)
    ...
    args, report = _report.parse(parser, __file__, argv)
    table = report.table(["case", "median ms"], title="...")
    table.add("default", f"{ms:.1f}")
    report.note("(a footnote printed and kept)")
    report.finish()

No hapticnav import: the versions are read from the installed distributions.
"""

from __future__ import annotations

import argparse
import errno
import fcntl
import importlib.metadata
import os
import platform
import re
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS_FILE = ROOT / "docs" / "benchmarks.md"
#: A marker: ``<!-- bench:NAME:begin -->`` or ``<!-- bench:NAME:end -->``.
MARKER = re.compile(r"<!-- bench:([A-Za-z0-9_.-]+):(begin|end) -->")
#: How long :func:`write_section` waits for another writer of the same folder, s.
LOCK_TIMEOUT_S = 60.0


class DocsFileError(ValueError):
    """A docs file whose markers do not pair up, or that cannot be written."""


def begin_marker(name: str) -> str:
    return f"<!-- bench:{name}:begin -->"


def end_marker(name: str) -> str:
    return f"<!-- bench:{name}:end -->"


def _line(text: str, index: int) -> int:
    return text.count("\n", 0, index) + 1


def check_markers(text: str, where: str = "the file") -> dict[str, tuple[int, int]]:
    """``{name: (start of its begin marker, end of its end marker)}`` of every section.

    Raises :class:`DocsFileError` naming the marker and its line unless every ``bench:`` marker
    pairs up: each name's begin once, then its end, no section inside another."""
    spans: dict[str, tuple[int, int]] = {}
    open_name, open_at = None, 0
    for match in MARKER.finditer(text):
        name, kind = match.groups()
        line = _line(text, match.start())
        if kind == "begin":
            if open_name is not None:
                raise DocsFileError(
                    f"{where}: line {line}: {match.group(0)} inside section {open_name!r} "
                    f"(begun line {_line(text, open_at)}, no {end_marker(open_name)} before it); "
                    "allowed: each begin marker followed by its own end marker"
                )
            if name in spans:
                raise DocsFileError(
                    f"{where}: line {line}: a second {match.group(0)}; allowed: one section "
                    f"named {name!r}"
                )
            open_name, open_at = name, match.start()
        else:
            if open_name != name:
                raise DocsFileError(
                    f"{where}: line {line}: {match.group(0)} without its "
                    f"{begin_marker(name)} before it; allowed: each end marker after its own "
                    "begin marker"
                )
            spans[name] = (open_at, match.end())
            open_name = None
    if open_name is not None:
        raise DocsFileError(
            f"{where}: line {_line(text, open_at)}: {begin_marker(open_name)} without "
            f"{end_marker(open_name)} after it; allowed: each begin marker followed by its own "
            "end marker (the file is left as it is)"
        )
    return spans


def replace_section(text: str, name: str, body: str, where: str = "the file") -> str:
    """``text`` with section ``name`` holding ``body`` (between its markers, which stay).

    Everything outside the section is kept byte for byte; a missing section is appended after
    a blank line. Raises :class:`DocsFileError` if the markers of ``text`` do not pair up, if
    ``name`` cannot be a marker's or if ``body`` holds a marker itself."""
    if not MARKER.fullmatch(begin_marker(name)):
        raise DocsFileError(f"section name: got {name!r}; allowed: letters, digits, _ . -")
    if MARKER.search(body):
        raise DocsFileError(f"section {name!r}: its body holds a bench: marker")
    body = body.strip("\n")
    section = f"{begin_marker(name)}\n{body}\n{end_marker(name)}"
    spans = check_markers(text, where)
    if name in spans:
        start, end = spans[name]
        return text[:start] + section + text[end:]
    if not text or text.endswith("\n\n"):
        gap = ""
    else:
        gap = "\n" if text.endswith("\n") else "\n\n"
    return text + gap + section + "\n"


def _read(path: Path) -> str:
    """The file's text exactly (no newline translation); "" if it does not exist."""
    try:
        with open(path, encoding="utf-8", newline="") as f:
            return f.read()
    except FileNotFoundError:
        return ""


def check_writable(path: Path) -> None:
    """Raises :class:`DocsFileError` unless ``write_section(path, ...)`` can succeed now: the
    folder exists and is writable, and the file (if any) has markers that pair up."""
    folder = path.parent
    if not folder.is_dir():
        raise DocsFileError(f"{path}: no folder {folder}; allowed: a file in an existing folder")
    if not os.access(folder, os.W_OK):
        raise DocsFileError(f"{path}: the folder {folder} is not writable")
    if path.exists() and not path.is_file():
        raise DocsFileError(f"{path}: not a regular file")
    check_markers(_read(path), str(path))


class _FolderLock:
    """An exclusive ``flock`` on a folder (the file itself is replaced, so its inode is not
    what two writers share), waited for at most ``timeout_s``."""

    def __init__(self, folder: Path, timeout_s: float):
        self.folder, self.timeout_s = folder, timeout_s

    def __enter__(self):
        self.fd = os.open(self.folder, os.O_RDONLY)
        deadline = time.monotonic() + self.timeout_s
        while True:
            try:
                fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return self
            except OSError as error:
                if error.errno not in (errno.EAGAIN, errno.EACCES):
                    os.close(self.fd)
                    raise
                if time.monotonic() >= deadline:
                    os.close(self.fd)
                    raise DocsFileError(
                        f"{self.folder}: another writer held its lock for {self.timeout_s:g} s"
                    ) from None
                time.sleep(0.1)

    def __exit__(self, *exc):
        fcntl.flock(self.fd, fcntl.LOCK_UN)
        os.close(self.fd)


def rewrite_file(
    path: Path, replace: Callable[[str], str], lock_timeout_s: float = LOCK_TIMEOUT_S
) -> None:
    """Rewrites ``path`` as ``replace(its text)``, atomically: the new text goes to a temporary
    file in the same folder, which then replaces the file (``os.replace``); the file's mode is
    kept. A ``replace`` that raises leaves the file untouched."""
    path = Path(path)
    with _FolderLock(path.parent, lock_timeout_s):
        old = _read(path)
        new = replace(old)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
                f.write(new)
                f.flush()
                os.fsync(f.fileno())
            mode = path.stat().st_mode & 0o777 if path.exists() else 0o644
            os.chmod(tmp, mode)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise


def write_section(path: Path, name: str, body: str, lock_timeout_s: float = LOCK_TIMEOUT_S):
    """Replaces (or appends) section ``name`` of ``path`` with ``body`` (see the module)."""
    rewrite_file(path, lambda text: replace_section(text, name, body, str(path)), lock_timeout_s)


# -- where and how a run was made -------------------------------------------------------------


def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The CPU's model name from ``/proc/cpuinfo`` (the platform's name if it has none)."""
    try:
        for line in cpuinfo.read_text(errors="replace").splitlines():
            key, sep, value = line.partition(":")
            if sep and key.strip() in ("model name", "Model", "Hardware") and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def load_average() -> tuple[float, float, float]:
    try:
        return os.getloadavg()
    except OSError:
        return (float("nan"),) * 3


def _version(distribution: str) -> str:
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def _git(root: Path, *args: str) -> str | None:
    try:
        done = subprocess.run(
            ["git", "-C", str(root), *args], capture_output=True, text=True, timeout=20
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout if done.returncode == 0 else None


def code_state(exclude: Sequence[Path] = (), root: Path = ROOT) -> dict:
    """The versions of hapticnav, drake, numpy and OpenCV (a closed-loop flight on the camera
    can end otherwise on another numerical library: the same code, other last bits), the
    commit of the checkout ``root`` and its uncommitted changes to tracked files
    (``exclude``: files not counted, e.g. the docs file written). Untracked files are not
    counted: the code imports none that no tracked file names."""
    state = {
        "hapticnav": _version("hapticnav"),
        "drake": _version("drake"),
        "numpy": _version("numpy"),
        "opencv": _version("opencv-python-headless"),
        "commit": None,
        "changed": [],
    }
    head = _git(root, "rev-parse", "--short", "HEAD")
    if head is None:
        return state
    state["commit"] = head.strip()
    pathspec = ["."]
    for path in exclude:
        try:
            pathspec.append(f":(exclude){Path(path).resolve().relative_to(root.resolve())}")
        except ValueError:
            pass  # outside the checkout: git does not see it
    status = _git(root, "status", "--porcelain", "--untracked-files=no", "--", *pathspec)
    if status is None:
        state["commit"] += " (git status failed)"
    else:
        state["changed"] = [line[3:] for line in status.splitlines() if line.strip()]
    return state


def _load(values: Sequence[float]) -> str:
    return " / ".join(f"{v:.2f}" for v in values)


def _duration(seconds: float) -> str:
    minutes, s = divmod(round(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    if hours:
        return f"{hours} h {minutes} min"
    return f"{minutes} min {s} s" if minutes else f"{s} s"


def provenance(
    command: str,
    started: datetime,
    wall_s: float,
    load_start: Sequence[float],
    load_end: Sequence[float],
    code: dict,
    cpu: str,
    cores: int | None,
) -> str:
    """The section's list of how and where its tables were made (Markdown)."""
    if code["commit"] is None:
        commit = "not a git checkout"
    elif code["changed"]:
        shown = ", ".join(f"`{p}`" for p in code["changed"][:6])
        more = f" and {len(code['changed']) - 6} more" if len(code["changed"]) > 6 else ""
        commit = f"git revision {code['commit']}, local changes to {shown}{more}"
    else:
        commit = f"git revision {code['commit']}, no local changes"
    return "\n".join(
        [
            f"- command: `{command}`",
            f"- date: {started:%Y-%m-%d %H:%M} UTC (took {_duration(wall_s)})",
            f"- machine: {cpu}, {cores} cores; load average (1 / 5 / 15 min) "
            f"{_load(load_start)} at the start, {_load(load_end)} at the end",
            f"- code: hapticnav {code['hapticnav']}, drake {code['drake']}, numpy "
            f"{code.get('numpy', '?')}, opencv-python-headless {code.get('opencv', '?')}; {commit}",
        ]
    )


# -- tables -----------------------------------------------------------------------------------


_print = partial(print, flush=True)


def _md_cell(value: str) -> str:
    return value.replace("|", "\\|").replace("\n", " ")


class Table:
    """A table printed as aligned columns row by row, kept for the Markdown section.

    ``columns``: headers, or ``(header, width)`` for a column wider than its header. The first
    column is left-aligned, the others right-aligned; cells are strings as they should read."""

    def __init__(self, columns: Sequence[str | tuple[str, int]], title: str = "", out=_print):
        self.title = title
        self.headers = [c if isinstance(c, str) else c[0] for c in columns]
        self.widths = [len(c) if isinstance(c, str) else max(len(c[0]), c[1]) for c in columns]
        self.rows: list[list[str]] = []
        self._out = out
        if title:
            self._out(f"\n{title}")
        self._out(self._console(self.headers))

    def _console(self, cells: Sequence[str]) -> str:
        first = f"{cells[0]:<{self.widths[0]}}"
        rest = [f"{c:>{w}}" for c, w in zip(cells[1:], self.widths[1:], strict=True)]
        return " ".join([first, *rest]).rstrip()

    def add(self, *cells) -> None:
        if len(cells) != len(self.headers):
            raise ValueError(f"a row of {len(cells)} cells for {len(self.headers)} columns")
        row = [str(c) for c in cells]
        self.rows.append(row)
        self._out(self._console(row))

    def markdown(self) -> str:
        lines = [f"**{self.title}**", ""] if self.title else []
        lines.append("| " + " | ".join(_md_cell(h) for h in self.headers) + " |")
        lines.append("|" + "|".join("---" for _ in self.headers) + "|")
        lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in self.rows]
        return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--write-docs`` and ``--docs-file``."""
    parser.add_argument(
        "--write-docs",
        action="store_true",
        help="replace this benchmark's section of the docs file with this run's tables "
        "(default: print only)",
    )
    parser.add_argument(
        "--docs-file",
        type=Path,
        default=DOCS_FILE,
        metavar="PATH",
        help="the file --write-docs writes (default: docs/benchmarks.md of this checkout)",
    )


class Report:
    """What one benchmark run prints and, with ``--write-docs``, writes (see the module)."""

    def __init__(
        self,
        script: str | Path,
        argv: Sequence[str],
        docs_file: Path | None = None,
        out=_print,
    ):
        script = Path(script).resolve()
        self.name = script.stem
        try:
            shown = script.relative_to(ROOT)
        except ValueError:
            shown = script
        self.command = shlex.join(["python", str(shown), *argv])
        self.docs_file = Path(docs_file) if docs_file is not None else None
        self.started = datetime.now(UTC)
        self._t0 = time.monotonic()
        self.load_start = load_average()
        self.code = code_state(exclude=[self.docs_file] if self.docs_file else [])
        self.blocks: list[Table | str] = []
        self._out = out
        if self.docs_file is not None:
            check_writable(self.docs_file)

    def table(self, columns: Sequence[str | tuple[str, int]], title: str = "") -> Table:
        """A new :class:`Table` of the section (its title and header printed now)."""
        table = Table(columns, title, out=self._out)
        self.blocks.append(table)
        return table

    def note(self, text: str) -> None:
        """A paragraph of the section, printed now."""
        self._out(text)
        self.blocks.append(text.strip("\n"))

    def section(self, load_end: Sequence[float] | None = None) -> str:
        """The section's Markdown body (heading, provenance, tables and notes)."""
        parts = [
            f"## {self.name}",
            f"Generated by `benchmarks/{self.name}.py --write-docs`; edits here are replaced "
            "on its next run.",
            provenance(
                self.command,
                self.started,
                time.monotonic() - self._t0,
                self.load_start,
                load_end or load_average(),
                self.code,
                cpu_model(),
                os.cpu_count(),
            ),
        ]
        for block in self.blocks:
            parts.append(block.markdown() if isinstance(block, Table) else block)
        return "\n\n".join(parts)

    def finish(self) -> None:
        """With ``--write-docs``: writes the section and says so. Exits with code 2 (the
        section printed, so the run is not lost) if the file cannot take it any more."""
        if self.docs_file is None:
            return
        body = self.section()
        try:
            write_section(self.docs_file, self.name, body)
        except (DocsFileError, OSError) as error:
            self._out(f"\n{begin_marker(self.name)}\n{body}\n{end_marker(self.name)}")
            print(f"error: --docs-file {self.docs_file}: {error}", file=sys.stderr)
            raise SystemExit(2) from None
        self._out(f"\nwrote section #{self.name} of {self.docs_file}")


def parse(
    parser: argparse.ArgumentParser, script: str | Path, argv: Sequence[str] | None = None
) -> tuple[argparse.Namespace, Report]:
    """Adds ``--write-docs`` / ``--docs-file`` to ``parser``, parses ``argv`` (the command
    line's by default) and starts the run's :class:`Report`. A docs file that could not take
    the section is a usage error (exit code 2) before the benchmark runs."""
    add_arguments(parser)
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    try:
        report = Report(script, argv, args.docs_file if args.write_docs else None)
    except DocsFileError as error:
        parser.error(f"--docs-file: {error}")
    return args, report
