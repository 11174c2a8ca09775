"""docs/notebook.md works as written: its Python cells, run in order against a real
`slosh serve`, finish and draw their figure."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from tests.service_helpers import ROOT, Service, _clean_env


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
    assert re.search(r"original fill 3: +\d+/210 ", done.stdout)
    assert Path(tmp_path / "apollo-closest-approach.png").stat().st_size > 10_000
    # the whole study's histories stack on one grid (40 of its runs separate at a grid time)
    assert "1266 histories on one grid of 601 times" in done.stdout
    assert Path(tmp_path / "apollo-separation-envelope.png").stat().st_size > 10_000
