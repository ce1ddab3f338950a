"""docs/README.md is the map of the docs: it links every page, and every link it has leads somewhere."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
LINK = re.compile(r"\]\(([^)#]+)(#[^)]*)?\)")


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation but - and _ dropped, spaces as -."""
    text = heading.strip().lower().replace("`", "")
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    return {slug(line.lstrip("#")) for line in page.read_text().splitlines() if line.startswith("#")}


def test_the_map_links_every_page_of_the_docs() -> None:
    linked = {target for target, _ in LINK.findall((DOCS / "README.md").read_text())}
    pages = {p.name for p in DOCS.glob("*.md")} - {"README.md"}
    assert pages <= linked, f"not on the map: {sorted(pages - linked)}"


def test_every_link_of_the_map_leads_to_a_page_and_a_heading() -> None:
    for target, anchor in LINK.findall((DOCS / "README.md").read_text()):
        page = (DOCS / target).resolve()
        assert page.is_file(), target
        if anchor:
            assert anchor[1:] in anchors(page), f"{target}{anchor}: no such heading"


def test_the_settings_page_is_the_typed_configs() -> None:
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "scripts/settings_reference.py", "--check"], cwd=ROOT)
    assert done.returncode == 0, "docs/settings.md differs from rlfd/config.py: run python scripts/settings_reference.py"
    from dataclasses import fields

    from rlfd.config import CONFIGS

    text = (DOCS / "settings.md").read_text()
    assert all(f"| `{f.name}` |" in text for c in CONFIGS.values() for f in fields(c))


def test_the_harbour_table_is_its_shipped_tests() -> None:
    import json
    import subprocess
    import sys

    page = (DOCS / "harbour-wide.md").read_text()
    done = subprocess.run([sys.executable, "scripts/harbour_results.py", "--check"], cwd=ROOT, capture_output=True)
    assert done.returncode == 0, "docs/harbour-wide.md's table is not its shipped tests: run scripts/harbour_results.py"
    tests = {p.stem: json.loads(p.read_text()) for p in (ROOT / "docs" / "results" / "harbour" / "tests").glob("*.json")}
    text = " ".join(page.split())
    def quoted(variant: str) -> str:  # "48, 41 and 54 % (seeds 10-12)": every shipped test of the variant
        seeds = sorted(int(name.rsplit("seed", 1)[1]) for name in tests if name.startswith(f"{variant}-seed"))
        values = [f"{100 * tests[f'{variant}-seed{s}']['success_rate']:.0f}" for s in seeds]
        return ", ".join(values[:-1]) + " and " + values[-1] + f" % (seeds {seeds[0]}-{seeds[-1]})"

    assert f"gives {quoted('learned')}" in text
    assert f"own model {quoted('known')}" in text
    assert f"grey-box model {quoted('greybox')}" in text
    assert f"TD3 from the region gives {quoted('td3')}" in text
    assert f"TD3 on the report seeds gives {quoted('report-td3')}" in text
    assert f"H = 20 gives {quoted('h20')}" in text  # the levers (examples/sweeps/harbour-levers.toml)
    assert f"MPPI gives {quoted('mppi')}" in text
    assert f"MPPI with H = 20 {quoted('mppi-h20')}" in text
    nmpc = tests["nmpc"]
    assert f"{round(nmpc['success_rate'] * 200)} of 200 ({100 * nmpc['success_rate']:.0f} %)" in text
    specialist = tests["specialist-sgac-governor-case1"]
    assert f"succeeds from {round(specialist['success_rate'] * 200)} of the 200 poses" in text


def test_the_width_rules_results_are_their_shipped_tests() -> None:
    """docs/harbour-wide.md's results of the width rule and the width-dagger rule, as the shipped tests give them."""
    import json

    text = " ".join((DOCS / "harbour-wide.md").read_text().split())
    folder = ROOT / "docs" / "results" / "harbour" / "tests"

    def wins(variant: str, seeds: tuple[int, ...]) -> list[int]:
        tests = [json.loads((folder / f"{variant}-seed{s}.json").read_text()) for s in seeds]
        return [round(t["success_rate"] * t["poses"]) for t in tests]

    def listed(values: list) -> str:
        return ", ".join(map(str, values[:-1])) + f" and {values[-1]}"

    wide, base = wins("nmpc-cap10-actor256x2", (10, 11, 12, 13)), wins("nmpc-cap10", (10, 11, 12, 13))
    assert f"succeeds from {listed(wide)} of the 200 held-out poses, against nmpc-cap10's {listed(base)}: " \
           f"{sum(200 - w for w in wide)} failures pooled against {sum(200 - w for w in base)}" in text
    dagger, plain = wins("nmpc-cap10-actor256x2-dagger", (11, 12, 13)), wide[1:]
    assert f"succeed from {listed(dagger)} of the 200 poses (seeds 11-13), against the plain 2 x 256 runs' " \
           f"{listed(plain)} after 1000 SGAC episodes: {sum(200 - w for w in dagger)} failures pooled against " \
           f"{sum(200 - w for w in plain)}" in text


def test_the_dagger_result_is_its_shipped_protocol_tests() -> None:
    """docs/harbour-wide.md's DAgger result: the protocol's final held-out tests (docs/results/harbour/dagger/)
    and the same runs' 1000-episode tests, as the page quotes them."""
    import json

    text = " ".join((DOCS / "harbour-wide.md").read_text().split())
    folder = ROOT / "docs" / "results" / "harbour"
    seeds = (10, 11, 12, 13)
    after = [json.loads((folder / "dagger" / f"nmpc-cap10-seed{s}.json").read_text())["final"] for s in seeds]
    before = [json.loads((folder / "tests" / f"nmpc-cap10-seed{s}.json").read_text()) for s in seeds]

    def wins(tests: list[dict]) -> list[int]:
        return [round(t["success_rate"] * t["poses"]) for t in tests]

    def listed(values: list) -> str:
        return ", ".join(map(str, values[:-1])) + f" and {values[-1]}"

    assert f"succeed from {listed(wins(after))} of the 200 held-out poses (seeds 10-13), against {listed(wins(before))}" in text
    assert f"{sum(200 - w for w in wins(after))} failures pooled against {sum(200 - w for w in wins(before))}" in text
    boundary = sum(t["reasons"]["boundary"] for t in after)
    assert f"boundary violations ({boundary} of {sum(200 - w for w in wins(after))}), with {sum(t['reasons']['contact'] for t in after)} contacts" in text
    start = [json.loads((folder / "dagger" / f"at700-nmpc-cap10-seed{s}.json").read_text()) for s in seeds]
    assert all(t["trained_episodes"] == 700 for t in start)
    assert f"`at700-*.json`): {listed(wins(start))}." in text
    drops = [b - a for a, b in zip(wins(after), wins(start))]
    assert f"by {min(drops)}-{max(drops)} poses" in text
    assert f"({sum(200 - w for w in wins(start))} failures pooled at episode 700, {sum(200 - w for w in wins(before))} at 1000)" in text
    errors, own = ([f"{t['median_final_position_error']:.3f}" for t in tests] for tests in (after, before))
    assert f"({errors[0]} and {errors[1]} m against {own[0]} and {own[1]} m)" in text
    assert f"({errors[2]} and {errors[3]} m against {own[2]} and {own[3]} m)" in text


def test_every_relative_link_of_the_docs_resolves() -> None:
    """Pages link files that exist (the notes files are fragments of the pages they are inserted into,
    and resolve from there: they are checked through those pages)."""
    pages = [*DOCS.glob("*.md"), *(DOCS / "results").glob("*.md"), ROOT / "README.md", ROOT / "experiments" / "README.md"]
    broken = []
    for page in pages:
        if page.name.endswith("notes.md") or page.name.startswith("notes") or page.name.endswith("_notes.md"):
            continue
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if not target.startswith(("http:", "https:", "mailto:")) and not (page.parent / target).exists():
                broken.append(f"{page.relative_to(ROOT)} -> {target}")
    assert not broken, broken
