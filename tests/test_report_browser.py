"""The report in a real browser: headless Chromium (Debian's ``chromium`` package; CI installs it).

The page carries a small script that, on window load, writes how many of its images decoded
(``naturalWidth > 0``) into ``body[data-images-loaded]`` and how many did not into
``data-images-broken``; Chromium's ``--dump-dom`` after a virtual-time budget gives the DOM as
it stands then. A screenshot checks that the page paints something a person can read.
"""

from __future__ import annotations

import html
import io
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from PIL import Image

from cvcts_eval import report
from cvcts_eval.cli import main
from test_report import LLVMPIPE, cost_sweep, gpu_rows, record, today_defaults, write_sweep


def _chromium() -> str | None:
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found:
        return found
    return "/usr/bin/chromium" if os.access("/usr/bin/chromium", os.X_OK) else None


CHROMIUM = _chromium()
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium is not installed "
                                                "(Debian: apt-get install chromium)"),
]
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars", "--mute-audio")


def run_chromium(page: Path, profile: Path, *args: str) -> subprocess.CompletedProcess:
    profile.mkdir(parents=True, exist_ok=True)
    done = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *args,
                           page.resolve().as_uri()],
                          capture_output=True, text=True, timeout=180,
                          env={**os.environ, "HOME": str(profile)})
    assert done.returncode == 0, done.stderr[-2000:]
    return done


@pytest.fixture(scope="module")
def page(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("browser")
    rows = gpu_rows() + [record("cvcts", today_defaults("cvcts"))]
    gpu = write_sweep(base / "gpu", rows, images_for=2)
    software = write_sweep(base / "software", cost_sweep("sphere_plane", LLVMPIPE))
    return report.build_report([gpu, software], base / "report", title="Browser check")


def test_every_image_and_plot_loads(page, tmp_path):
    html = page.read_text()
    expected = len(re.findall(r"<img\b", html))
    assert expected > 10
    dom = run_chromium(page, tmp_path / "profile", "--virtual-time-budget=10000",
                       "--dump-dom").stdout
    body = re.search(r"<body[^>]*>", dom)
    assert body, dom[:500]
    attrs = dict(re.findall(r'data-images-(\w+)="(\d+)"', body.group(0)))
    assert attrs, f"the page's load script did not run: {body.group(0)}"
    assert int(attrs["total"]) == expected
    assert int(attrs["loaded"]) == expected and int(attrs["broken"]) == 0, attrs
    # nothing in the rendered page points outside it but the link to the newest GPU report
    outside = [url for url in re.findall(r"""\b(?:src|href)\s*=\s*["']([^"']+)""", dom)
               if not url.startswith(("data:image/png;base64,", "#"))]
    assert len(outside) <= 1 and all(u.endswith("/report/index.html") for u in outside), outside


def test_a_broken_image_would_be_counted(page, tmp_path):
    """The discriminating twin: the same page with one image made undecodable reports it."""
    html = page.read_text()
    broken = re.sub(r'src="data:image/png;base64,[^"]{0,40}', 'src="data:image/png;base64,AAAA',
                    html, count=1)
    twin = tmp_path / "twin.html"
    twin.write_text(broken)
    dom = run_chromium(twin, tmp_path / "profile", "--virtual-time-budget=10000",
                       "--dump-dom").stdout
    attrs = dict(re.findall(r'data-images-(\w+)="(\d+)"', re.search(r"<body[^>]*>", dom).group(0)))
    assert int(attrs["broken"]) == 1


def test_the_verdict_is_on_the_first_screen(page, tmp_path):
    """A 1280 x 800 window shows the verdict's sentences without scrolling; they name both
    methods' defaults or say plainly that the records hold none."""
    findings = json.loads((page.parent / "findings.json").read_text())
    verdicts = [f["text"] for f in findings if f["kind"] == "verdict"]
    assert verdicts
    dom = run_chromium(page, tmp_path / "profile", "--window-size=1280,800",
                       "--virtual-time-budget=10000", "--dump-dom").stdout
    body = re.search(r"<body[^>]*>", dom).group(0)
    bottom = re.search(r'data-verdict-bottom="(\d+)"', body)
    assert bottom, body
    assert 0 < int(bottom.group(1)) <= 800, bottom.group(1)
    # the headline figure follows the verdict and starts on the same screen
    headline = re.search(r'data-headline-top="(\d+)"', body)
    assert headline and int(bottom.group(1)) < int(headline.group(1)) < 800, body
    text = html.unescape(re.sub(r"<[^>]+>", "", dom.split('id="verdict"')[1].split("</section>")[0]))
    for sentence in verdicts:
        assert sentence in " ".join(text.split()), sentence
        assert "CSM's defaults" in sentence
        assert "CVCTS's defaults" in sentence or "no CVCTS point at its defaults" in sentence


def test_the_page_paints(page, tmp_path):
    shot = tmp_path / "shot.png"
    run_chromium(page, tmp_path / "profile", "--window-size=1280,2400",
                 "--virtual-time-budget=10000", f"--screenshot={shot}")
    data = shot.read_bytes()
    assert data.startswith(b"\x89PNG")
    with Image.open(io.BytesIO(data)) as im:
        im = im.convert("RGB")
        assert im.size == (1280, 2400)
        colors = im.getcolors(maxcolors=1 << 20)
        assert colors is not None and len(colors) > 200         # text, plots: not a blank page
        # ink on most bands of the page (nothing collapsed to an empty strip)
        grey = im.convert("L")
        bands = [grey.crop((0, y, 1280, y + 200)).getextrema() for y in range(0, 2400, 200)]
        assert sum(lo < 128 for lo, _ in bands) >= 9, bands


def test_a_real_quick_sweep_reports_and_loads_in_the_browser(ctx, tmp_path, capsys):
    """What `make report` does on a CPU, end to end and smaller: sweep, report, open."""
    root = Path(__file__).resolve().parents[1]
    sweep_dir, out = tmp_path / "sweep", tmp_path / "report"
    assert main(["sweep", str(root / "scenes" / "dragon_plane.toml"), "--grid", "quick", "--quick",
                 "--out", str(sweep_dir), "--soft-rays", "1", "--quiet", "--no-voxel-truth",
                 "--set", "render.width=48", "--set", "render.height=48"]) == 0
    assert main(["report", str(sweep_dir), "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip().endswith("index.html")
    page = out / "index.html"
    html = page.read_text()
    assert "llvmpipe" in html and html.count("<img") >= 10
    dom = run_chromium(page, tmp_path / "profile", "--virtual-time-budget=10000",
                       "--dump-dom").stdout
    attrs = dict(re.findall(r'data-images-(\w+)="(\d+)"', re.search(r"<body[^>]*>", dom).group(0)))
    assert int(attrs["loaded"]) == html.count("<img") and int(attrs["broken"]) == 0, attrs
