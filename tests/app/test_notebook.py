"""docs/notebook.md works as written: its Python cells, run in order against a real
`slosh serve`, finish and draw their figure; and the Apollo study they run gives its
headline counts (the golden test of the study's answers)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from tests.service_helpers import ROOT, Service, _clean_env

# The notebook's cell lines ("original fill 3: 156/210  0.743 [...]") and the Apollo study's
# headline: retrograde runs of the 210 in each cell of sequence and fill, 244 of 1,260 in all.
CELL = re.compile(r"^ *(original|revised) fill (\d): +(\d+)/(\d+) ", re.M)
HEADLINE = {
    ("original", "1"): (10, 210),
    ("original", "2"): (78, 210),
    ("original", "3"): (156, 210),
    ("revised", "1"): (0, 210),
    ("revised", "2"): (0, 210),
    ("revised", "3"): (0, 210),
}


def test_the_notebook_runs_as_written(tmp_path):
    cells = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "notebook.md").read_text(), re.S)
    assert len(cells) == 4
    script = tmp_path / "notebook.py"
    script.write_text("\n".join(cells))
    service = Service(tmp_path / "slosh.db", workers=2).start()
    try:
        done = subprocess.run(
            [sys.executable, str(script)],
            cwd=tmp_path,
            env={**_clean_env(), "SLOSH_URL": service.url},
            capture_output=True,
            text=True,
            timeout=300,
        )
    finally:
        service.stop()
    assert done.returncode == 0, done.stderr
    assert "succeeded 1266 runs" in done.stdout
    # the study's headline counts (docs/apollo.md): a change of any answer shows here
    cells = {(m[1], m[2]): (int(m[3]), int(m[4])) for m in CELL.finditer(done.stdout)}
    assert cells == HEADLINE, cells
    assert f"{sum(n for n, _ in HEADLINE.values())} retrograde runs plotted" in done.stdout
    assert Path(tmp_path / "apollo-closest-approach.png").stat().st_size > 10_000
    # the whole study's histories stack on one grid (40 of its runs separate at a grid time)
    assert "1266 histories on one grid of 601 times" in done.stdout
    assert Path(tmp_path / "apollo-separation-envelope.png").stat().st_size > 10_000
