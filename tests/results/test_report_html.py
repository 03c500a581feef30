"""The self-contained HTML report of a real run, beside report.md, and the report CLI's options."""

from __future__ import annotations

import base64
import re
from html.parser import HTMLParser

import pytest

from quadcosim import cli
from quadcosim.results import report, report_html
from quadcosim.results.layout import ANIMATION_FILE, REPORT_HTML_FILE
from quadcosim.results.load import load_run

from short_flights import fly


class Page(HTMLParser):
    """What a page holds: its tags, every attribute value, and the text of each element kind."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.attrs: list[tuple[str, str, str]] = []
        self.text: list[str] = []
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.attrs += [(tag, k, v or "") for k, v in attrs]

    def handle_data(self, data):
        self.text.append(data)

    def images(self) -> list[str]:
        return [v for tag, k, v in self.attrs if tag == "img" and k == "src"]


@pytest.fixture(scope="module")
def reported(tmp_path_factory):
    """paper_disturbance for 30 s, flown without figures, then reported with them."""
    folder = fly(tmp_path_factory.mktemp("html"), "paper_disturbance", 30.0)
    assert "not drawn" in (folder / "report.html").read_text(encoding="utf-8")
    run = load_run(folder)
    report.write_report(run)
    return run


def test_html_is_self_contained_and_embeds_every_figure_and_the_animation(reported):
    folder = reported.folder
    text = (folder / REPORT_HTML_FILE).read_text(encoding="utf-8")
    page = Page(text)
    assert page.tags[0] == "html" and "body" in page.tags and "table" in page.tags
    assert "script" not in page.tags and "link" not in page.tags and "iframe" not in page.tags
    assert not re.search(r"https?:", text)  # nothing is fetched from anywhere
    assert all(v.startswith("data:") for tag, k, v in page.attrs if k in ("src", "href"))
    embedded = [base64.b64decode(src.split(",", 1)[1]) for src in page.images()]
    figures = sorted((folder / "figures").glob("*.png"))
    assert len(figures) == 15
    on_disk = [p.read_bytes() for p in figures] + [(folder / "figures" / ANIMATION_FILE).read_bytes()]
    assert sorted(embedded) == sorted(on_disk)  # each figure and the GIF, byte for byte, once
    assert sum(src.startswith("data:image/gif;base64,") for src in page.images()) == 1
    assert "Partial run" not in text


def test_html_says_what_the_markdown_says(reported):
    folder = reported.folder
    md = (folder / "report.md").read_text(encoding="utf-8")
    page = Page((folder / REPORT_HTML_FILE).read_text(encoding="utf-8"))
    words = " ".join(page.text)
    assert page.tags.count("table") == md.count("\n|---")
    for heading in re.findall(r"(?m)^#+ (.+)$", md):
        assert heading in words
    for row in ("leader", "follower1", "follower2", "Rejection time"):
        assert row in words
    md_images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert len(md_images) == 15 and f"](figures/{ANIMATION_FILE})" in md  # the GIF is linked


def test_rerun_gives_the_same_bytes(reported, tmp_path):
    report.write_report(reported, tmp_path)  # elsewhere: nothing in the reports depends on the folder
    for name in ("report.md", "report.html", f"figures/{ANIMATION_FILE}", "figures/traj_z.png"):
        assert (tmp_path / name).read_bytes() == (reported.folder / name).read_bytes(), name


def test_partial_run_without_figures_says_both(reported, tmp_path):
    report.write_report(reported, tmp_path, status="interrupted", figures=False)
    assert not (tmp_path / "figures").exists()
    for name in ("report.md", "report.html"):
        text = (tmp_path / name).read_text(encoding="utf-8")
        assert "Partial run" in text and "interrupted" in text, name
        assert "quadcosim report" in text and "not drawn" in text, name
    page = Page((tmp_path / "report.html").read_text(encoding="utf-8"))
    assert page.images() == [] and "table" in page.tags


def test_report_cli_no_figures_and_workers(reported, tmp_path, capsys):
    out = tmp_path / "quick"
    assert cli.main(["report", str(reported.folder), "--out", str(out), "--no-figures"]) == 0
    assert capsys.readouterr().out.strip() == str(out / "report.md")
    assert (out / "report.html").exists() and not (out / "figures").exists()
    full = tmp_path / "full"
    assert cli.main(["report", str(reported.folder), "--out", str(full), "--workers", "2"]) == 0
    assert (full / "report.html").read_bytes() == (reported.folder / "report.html").read_bytes()


def test_report_modules_document_their_public_functions():
    import inspect

    from quadcosim.results import animation, figures

    for module in (figures, animation, report, report_html):
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
                continue
            if inspect.isfunction(obj) or inspect.isclass(obj):
                assert (obj.__doc__ or "").strip(), f"{module.__name__}.{name} has no docstring"
