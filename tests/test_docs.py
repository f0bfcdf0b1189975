"""The documentation stays true: every relative link and image of README.md and docs/*.md
resolves (the file exists; an ``#anchor`` is a heading of the target, by GitHub's slugs, an
explicit anchor, or a benchmark's section marker in docs/benchmarks.md), the defaults tables of
docs/design.md give the code's defaults (``Scenario()`` and ``scenarios/default.yaml``) for the
scenario field each row names, and the README's test command is the one CI runs."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from hapticnav.config.scenario import DEFAULT_SCENARIO, Scenario, load_scenario

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DESIGN = ROOT / "docs" / "design.md"
DOCS = [README, *sorted((ROOT / "docs").glob("*.md"))]

_FENCE = re.compile(r"^\s*(```|~~~)")
_INLINE_CODE = re.compile(r"`[^`]*`")
_MD_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_HTML_LINK = re.compile(r"<(?:img|a)\b[^>]*?\b(?:src|href)=\"([^\"]+)\"", re.IGNORECASE)
_HTML_ANCHOR = re.compile(r"<a\b[^>]*?\b(?:id|name)=\"([^\"]+)\"", re.IGNORECASE)
_BENCH_MARKER = re.compile(r"<!--\s*bench:([\w.-]+):begin\s*-->")
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")


def _prose_lines(text: str) -> list[tuple[int, str]]:
    """(line number, line) of the lines outside fenced code blocks."""
    lines, fenced = [], False
    for number, line in enumerate(text.splitlines(), 1):
        if _FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            lines.append((number, line))
    return lines


def github_slug(heading: str) -> str:
    """GitHub's anchor of a heading: its text (links and emphasis reduced to their words),
    lower case, every character but letters, digits, ``_``, ``-`` and spaces dropped, spaces
    turned into ``-``."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # [words](target) -> words
    text = re.sub(r"<[^>]+>", "", text)  # inline HTML
    text = text.replace("`", "").replace("*", "")
    text = re.sub(r"(?<!\w)_+|_+(?!\w)", "", text)  # _emphasis_, not snake_case
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """The anchors a link into ``path`` may name: its headings' slugs (a repeated slug gets
    ``-1``, ``-2``, ... as on GitHub), explicit ``<a id=...>`` / ``<a name=...>`` anchors, and
    the names of ``<!-- bench:NAME:begin -->`` markers."""
    text = path.read_text(encoding="utf-8")
    found: set[str] = set()
    seen: dict[str, int] = {}
    for _, line in _prose_lines(text):
        m = _HEADING.match(line)
        if m:
            slug = github_slug(m.group(2))
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            found.add(slug if n == 0 else f"{slug}-{n}")
    for _, line in _prose_lines(text):
        line = _INLINE_CODE.sub("", line)
        found.update(a.lower() for a in _HTML_ANCHOR.findall(line))
        found.update(_BENCH_MARKER.findall(line))
    return found


def links(path: Path) -> list[tuple[int, str]]:
    """(line number, target) of the relative links and images of a markdown file, outside code
    (fenced blocks and inline code spans); web and mail addresses are left out."""
    found = []
    for number, line in _prose_lines(path.read_text(encoding="utf-8")):
        line = _INLINE_CODE.sub("", line)
        for target in _MD_LINK.findall(line) + _HTML_LINK.findall(line):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.IGNORECASE):  # http:, mailto:, ...
                continue
            found.append((number, target))
    return found


def broken_links(path: Path) -> list[str]:
    """One line per link or image of ``path`` that does not resolve: the file and line, the
    target, and what is missing."""
    errors = []
    for number, target in links(path):
        where = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
        file_part, _, anchor = target.partition("#")
        resolved = (path.parent / file_part).resolve() if file_part else path
        if not resolved.exists():
            errors.append(f"{where}:{number}: {target}: no file {resolved}")
            continue
        if anchor:
            if resolved.suffix != ".md":
                errors.append(f"{where}:{number}: {target}: an anchor into a non-markdown file")
            elif anchor not in anchors(resolved):
                errors.append(f"{where}:{number}: {target}: no heading or anchor #{anchor}")
    return errors


# -- the defaults tables -----------------------------------------------------------------------

#: Units a value may carry, and their factor to the SI value a field holds.
UNITS = {
    "kHz": 1e3,
    "Hz": 1.0,
    "ms": 1e-3,
    "mm": 1e-3,
    "cm": 1e-2,
    "mJ": 1e-3,
    "m/s": 1.0,
    "N s/m": 1.0,
    "N/m": 1.0,
    "s⁻¹": 1.0,
    "kg": 1.0,
    "px": 1.0,
    "°": 1.0,
    "m": 1.0,
    "s": 1.0,
    "N": 1.0,
    "J": 1.0,
}
_QUANTITY = re.compile(
    r"(?<![\w.])(-?\d+(?:\.\d+)?)\s*("
    + "|".join(re.escape(u) for u in sorted(UNITS, key=len, reverse=True))
    + r")?(?![\w/])"
)
#: The units a field's name allows, by its suffix (longest first); no suffix: a plain number.
SUFFIX_UNITS = [
    ("_N_s_per_m", {"N s/m"}),
    ("_N_per_m", {"N/m"}),
    ("_m_per_s", {"m/s"}),
    ("_per_s", {"s⁻¹"}),
    ("_hz", {"Hz", "kHz"}),
    ("_deg", {"°"}),
    ("_px", {"px"}),
    ("_kg", {"kg"}),
    ("_J", {"J", "mJ"}),
    ("_N", {"N"}),
    ("_m", {"m", "cm", "mm"}),
    ("_s", {"s", "ms"}),
]


def parse_values(cell: str) -> list:
    """The values a table cell states: a `code` string, true / false, or every number with its
    unit in order, each as ``(SI value, unit)``."""
    cell = cell.strip()
    if re.fullmatch(r"`[^`]+`", cell):
        return [cell.strip("`")]
    if cell in ("true", "false"):
        return [cell == "true"]
    return [(float(n) * UNITS.get(u, 1.0), u) for n, u in _QUANTITY.findall(cell)]


def parse_fields(cell: str) -> list[str | None]:
    """The field paths a table cell names, comma separated: a `dotted.path` each, or ``—`` (a
    constant of the code, not a scenario field: None)."""
    entries = []
    for entry in cell.split(","):
        entry = entry.strip()
        if entry == "—":
            entries.append(None)
        elif re.fullmatch(r"`[A-Za-z_][\w.\[\]]*`", entry):
            entries.append(entry.strip("`"))
        else:
            raise ValueError(f"field cell {cell!r}: {entry!r} is neither `a.field.path` nor —")
    return entries


def field_value(root, path: str):
    """The value at a dotted field path (``camera.render_delay_s``, ``room.size_m[0]``)."""
    value = root
    for part in path.split("."):
        name, *indices = re.split(r"[\[\]]+", part.strip("]"))
        value = getattr(value, name)
        for i in indices:
            value = value[int(i)]
    return value


def tables(text: str) -> list[tuple[list[str], list[tuple[int, list[str]]]]]:
    """Every markdown table of ``text``: (header cells, [(line number, row cells)])."""

    def cells(line: str) -> list[str]:
        return [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]

    found, lines = [], _prose_lines(text)
    i = 0
    while i < len(lines) - 1:
        _, line = lines[i]
        if line.lstrip().startswith("|") and re.fullmatch(r"\s*\|?[\s:|-]+\|?\s*", lines[i + 1][1]):
            header, rows = cells(line), []
            i += 2
            while i < len(lines) and lines[i][1].lstrip().startswith("|"):
                rows.append((lines[i][0], cells(lines[i][1])))
                i += 1
            found.append((header, rows))
        else:
            i += 1
    return found


def defaults_errors(text: str, scenarios: dict[str, object]) -> tuple[list[str], int]:
    """(one line per stated default that is not the code's, the number of values checked) over
    every table of ``text`` with a field column (``field`` or ``rate field``) and a default
    column (``default`` or ``default rate``), against each scenario of ``scenarios``."""
    errors, checked, found = [], 0, 0
    for header, rows in tables(text):
        field_col = next((header.index(h) for h in ("field", "rate field") if h in header), None)
        value_col = next(
            (header.index(h) for h in ("default", "default rate") if h in header), None
        )
        if field_col is None or value_col is None:
            continue
        found += 1
        for number, row in rows:
            where = f"line {number}"
            try:
                paths = parse_fields(row[field_col])
            except ValueError as e:
                errors.append(f"{where}: {e}")
                continue
            if all(p is None for p in paths):
                continue
            values = parse_values(row[value_col])
            if len(values) != len(paths):
                errors.append(
                    f"{where}: {len(values)} value(s) in {row[value_col]!r} for "
                    f"{len(paths)} field(s) in {row[field_col]!r}"
                )
                continue
            for path, stated in zip(paths, values, strict=True):
                if path is None:
                    continue
                if isinstance(stated, tuple):
                    number_value, unit = stated
                    allowed = next((u for s, u in SUFFIX_UNITS if path.endswith(s)), {""})
                    if unit not in allowed:
                        errors.append(
                            f"{where}: {path}: unit {unit or '(none)'!r}; allowed: "
                            f"{sorted(allowed)}"
                        )
                        continue
                    stated = number_value
                for label, scenario in scenarios.items():
                    try:
                        actual = field_value(scenario, path)
                    except (AttributeError, IndexError, ValueError):
                        errors.append(f"{where}: {path}: no such field in {label}")
                        continue
                    checked += 1
                    if not _same(stated, actual):
                        errors.append(
                            f"{where}: {path}: the table says {stated!r}, {label} {actual!r}"
                        )
    if found == 0:
        errors.append("no defaults table (a `field` or `rate field` column beside a default)")
    return errors, checked


def _same(stated, actual) -> bool:
    if isinstance(stated, bool) or isinstance(actual, bool):
        return stated is actual
    if isinstance(stated, str) and isinstance(actual, float) and stated == ".inf":
        return math.isinf(actual) and actual > 0  # YAML's infinity, as a scenario writes it
    if isinstance(stated, str) or isinstance(actual, str):
        return stated == actual
    return math.isclose(float(stated), float(actual), rel_tol=1e-9, abs_tol=1e-12)


# -- the tests ---------------------------------------------------------------------------------


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_every_link_and_image_resolves(path):
    assert broken_links(path) == []


def test_the_pages_link_to_each_other():
    """The README reaches every page of docs/, and the link finder sees the links."""
    linked = {(README.parent / t.partition("#")[0]).resolve() for _, t in links(README)}
    pages = [p for p in DOCS if p != README]
    assert [p.name for p in pages if p.resolve() not in linked] == []


def test_the_pictures_in_docs_images_are_shown():
    """Every committed picture is shown on some page, so none is left to rot unseen."""
    shown = {
        (p.parent / target.partition("#")[0]).resolve() for p in DOCS for _, target in links(p)
    }
    unshown = [p.name for p in sorted((ROOT / "docs" / "images").glob("*.png")) if p not in shown]
    assert unshown == []
    assert (ROOT / "diagrams" / "hapticnav.svg").resolve() in shown


def test_design_defaults_are_the_codes():
    scenarios = {
        "Scenario()": Scenario(),
        "scenarios/default.yaml": load_scenario(DEFAULT_SCENARIO),
    }
    errors, checked = defaults_errors(DESIGN.read_text(encoding="utf-8"), scenarios)
    assert errors == []
    assert checked >= 2 * 70  # both tables, every row, against both sources


def test_the_readme_quickstart_is_what_ci_runs():
    readme = README.read_text(encoding="utf-8")
    install = (
        "python3 -m venv .venv && .venv/bin/pip install -e '.[test]'"
        " && .venv/bin/hapticnav simulate"
    )
    assert install in readme
    test_command = ".venv/bin/python -m pytest"
    assert f"\n{test_command}\n" in readme
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert test_command in ci


# -- the checks themselves catch what they are for -----------------------------------------------


def test_github_slugs():
    assert (
        github_slug("8. Departures from the paper, and why")
        == "8-departures-from-the-paper-and-why"
    )
    assert github_slug("bench_paper_experiment") == "bench_paper_experiment"
    assert github_slug("Meshcat, live and recorded") == "meshcat-live-and-recorded"
    assert github_slug("The `energy` report of a *run*") == "the-energy-report-of-a-run"
    assert github_slug("Frames, units and signs") == "frames-units-and-signs"


def test_a_broken_link_or_anchor_is_named(tmp_path):
    (tmp_path / "docs").mkdir()
    page = tmp_path / "docs" / "page.md"
    (tmp_path / "docs" / "other.md").write_text(
        "# Other\n\n## A section\n\n<!-- bench:bench_x:begin -->\n<!-- bench:bench_x:end -->\n"
    )
    page.write_text(
        "# Page\n\n"
        "[fine](other.md#a-section) [marker](other.md#bench_x) [self](#page)\n"
        "[gone](missing.md) ![gone](images/none.png) [bad anchor](other.md#nowhere)\n"
        "`[in code](missing.md)`\n```\n[in a block](missing.md)\n```\n"
        '<img src="images/none2.png"> [web](https://example.org/x.md)\n'
    )
    errors = broken_links(page)
    assert len(errors) == 4, errors
    assert any("missing.md" in e for e in errors)
    assert any("images/none.png" in e for e in errors)
    assert any("#nowhere" in e for e in errors)
    assert any("images/none2.png" in e for e in errors)


def test_a_drifted_default_is_named():
    scenario = {"Scenario()": Scenario()}
    table = (
        "| quantity | field | default |\n|---|---|---|\n"
        "| render delay | `camera.render_delay_s` | 18 ms |\n"
        "| perception delay | `camera.perception_delay_s` | 18 ms |\n"
        "| image width | `camera.width_px` | 752 px |\n"
        "| renderer | `camera.renderer` | `vtk` |\n"
        "| cube | `perception.occupancy.cube_size_m` | 10 ms |\n"
        "| nothing | `camera.no_such_field` | 1 s |\n"
        "| a constant | — | 3 Hz |\n"
    )
    errors, checked = defaults_errors(table, scenario)
    assert checked == 4  # the delays, the width and the renderer
    assert len(errors) == 4, errors
    assert any("camera.perception_delay_s" in e and "0.012" in e for e in errors)
    assert any("camera.renderer" in e for e in errors)
    assert any("cube_size_m: unit 'ms'" in e for e in errors)
    assert any("no_such_field" in e for e in errors)
    rates = (
        "| name | default rate | rate field |\n|---|---|---|\n"
        "| `safety_filter` | 100 Hz planes, limits at 1 kHz"
        " | `safety.rate_hz`, `virtual_slave.rate_hz` |\n"
        "| `live_panel` | 50 Hz controls, 2.5 kHz hand | —, `operator.rate_hz` |\n"
        "| `x` | 2 kHz | `operator.rate_hz`, `channel.rate_hz` |\n"
    )
    errors, checked = defaults_errors(rates, scenario)
    assert checked == 3
    assert len(errors) == 1 and "2 field(s)" in errors[0], errors
