"""Every test starts from the settings' defaults, not from the developer's shell.

`slosh.settings.Settings` reads SLOSH_* variables from the environment; a developer's
SLOSH_API_KEY (or any other) would otherwise reach every in-process app and store the
tests build, and the services they start (`tests/service_helpers._clean_env` strips them
there too). A test that wants a setting passes it, or sets the variable itself.
"""

from __future__ import annotations

import os

import pytest


def pytest_configure(config: pytest.Config) -> None:
    for name in [name for name in os.environ if name.startswith("SLOSH_")]:
        del os.environ[name]
