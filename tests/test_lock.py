"""requirements.lock against pyproject.toml and the Dockerfile, offline.

The image installs every dependency from the lock (exact versions, hashes), so an image
rebuilt later computes the same numbers. These checks keep the lock honest: every runtime
dependency pinned (the `dask` extra's too: the same image runs `dask worker`), at a version
its pyproject specifier allows, with exact pins and hashes only, no test tooling, for the
image's Python; and the Dockerfile installing from it.
"""

from __future__ import annotations

import re
import tomllib

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

from tests.service_helpers import ROOT

LOCK = ROOT / "requirements.lock"
PYPROJECT = ROOT / "pyproject.toml"
DOCKERFILE = ROOT / "Dockerfile"
ROOT_VIA = "slosh (pyproject.toml)"  # how pip-compile marks what pyproject.toml asks for
IMAGE_EXTRAS = ("dask",)  # the extras the image carries (docs/scale-out.md, "In Docker")
PIN = re.compile(r"^(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)==(?P<version>[^\s;\\]+)(?P<rest>.*)$")
LOCK_INSTALL = r"\bpip install --require-hashes -r requirements\.lock\b"
PACKAGE_INSTALL = r"\bpip install --no-deps \.(\s|$)"
HASH = re.compile(r"^--hash=sha256:[0-9a-f]{64}(?:\s*\\)?$")


def parse_lock(text: str) -> tuple[dict[str, dict], list[str]]:
    """{canonical name: {"version", "hashes", "via"}} of the pins, and the problems found:
    anything but an exact `name==version` pin, its hashes and pip-compile's comments."""
    pins: dict[str, dict] = {}
    problems: list[str] = []
    current: dict | None = None
    via_list = False
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            comment = line.lstrip("#").strip()
            if current is not None and comment.startswith("via"):
                rest = comment.removeprefix("via").strip()
                via_list = not rest
                if rest:
                    current["via"].append(rest)
            elif current is not None and via_list and raw.startswith("    #   "):
                current["via"].append(comment)
            else:
                via_list = False
            continue
        via_list = False
        if line.startswith("--hash="):
            if current is None or not HASH.match(line):
                problems.append(f"line {number}: {line!r} is not a sha256 hash of the pin above")
            else:
                current["hashes"].append(line.split(":", 1)[1].rstrip(" \\"))
            continue
        match = PIN.match(line)
        if match is None or match["rest"].strip() not in ("", "\\"):
            problems.append(f"line {number}: {line!r} is not an exact pin `name==version`")
            current = {"hashes": [], "via": []}  # its hashes and comments, then, belong to no pin
            continue
        name = canonicalize_name(match["name"])
        if name in pins:
            problems.append(f"line {number}: {name} is pinned twice")
        current = pins[name] = {"version": match["version"], "hashes": [], "via": []}
    for name, pin in pins.items():
        try:
            Version(pin["version"])
        except ValueError:
            problems.append(f"{name}=={pin['version']}: not a version")
        if not pin["hashes"]:
            problems.append(f"{name}=={pin['version']}: no hash (the image installs with --require-hashes)")
    return pins, problems


def lock_problems(pyproject_text: str, lock_text: str) -> list[str]:
    """What is wrong with the lock for this pyproject.toml (empty: nothing)."""
    project = tomllib.loads(pyproject_text)["project"]
    pins, problems = parse_lock(lock_text)
    extras = project.get("optional-dependencies", {})
    runtime = [Requirement(r) for r in project["dependencies"] + [r for e in IMAGE_EXTRAS for r in extras[e]]]
    runtime_names = {canonicalize_name(r.name) for r in runtime}
    environment = {"python_version": "3.11", "python_full_version": "3.11.0", "sys_platform": "linux"}
    environment |= {"platform_system": "Linux", "os_name": "posix"}
    for requirement in runtime:
        if requirement.marker is not None and not requirement.marker.evaluate(environment):
            continue
        pin = pins.get(canonicalize_name(requirement.name))
        if pin is None:
            problems.append(f"{requirement}: a runtime dependency the lock does not pin")
        elif not requirement.specifier.contains(pin["version"], prereleases=True):
            problems.append(f"{requirement}: the lock pins {pin['version']}, outside the specifier")
    # what the lock says pyproject.toml asked for must be a runtime dependency: not a test
    # extra (the image has none) nor one since dropped from pyproject.toml
    for name, pin in pins.items():
        if not pin["via"]:
            problems.append(f"{name}: no `# via` annotation (regenerate the lock with pip-compile)")
        elif ROOT_VIA in pin["via"] and name not in runtime_names:
            problems.append(f"{name}: pinned for pyproject.toml, which does not ask for it at run time")
    known = set(pins)
    for name, pin in pins.items():
        for parent in pin["via"]:
            if parent != ROOT_VIA and canonicalize_name(parent.split()[0]) not in known:
                problems.append(f"{name}: needed by {parent}, which the lock does not pin")
    return problems


def image_python(dockerfile_text: str) -> str:
    match = re.search(r"^FROM\s+python:(\d+\.\d+)", dockerfile_text, re.MULTILINE)
    assert match, "the Dockerfile's base image is not python:X.Y"
    return match[1]


def docker_problems(dockerfile_text: str, lock_text: str) -> list[str]:
    """What keeps the image from installing exactly the lock (empty: nothing)."""
    problems = []
    lines = [line.strip() for line in dockerfile_text.replace("\\\n", " ").splitlines()]
    lines = [line for line in lines if not line.startswith("#")]

    def first(pattern: str) -> int | None:
        return next((i for i, line in enumerate(lines) if re.search(pattern, line)), None)

    copy_at = first(r"^COPY\s.*\brequirements\.lock\b")
    lock_at = first(LOCK_INSTALL)
    package_at = first(PACKAGE_INSTALL)
    if copy_at is None:
        problems.append("the Dockerfile does not COPY requirements.lock")
    if lock_at is None:
        problems.append("the Dockerfile does not `pip install --require-hashes -r requirements.lock`")
    if package_at is None:
        problems.append("the Dockerfile does not install the package with `pip install --no-deps .`")
    if None not in (copy_at, lock_at, package_at) and not copy_at < lock_at < package_at:
        problems.append("the Dockerfile must copy the lock, install it, then the package")
    other = [
        line
        for line in lines
        if re.search(r"\bpip install\b", line)
        and not re.search(LOCK_INSTALL, line)
        and not re.search(PACKAGE_INSTALL, line)
    ]
    problems += [f"the Dockerfile installs outside the lock: {line!r}" for line in other]
    header = re.search(r"autogenerated by pip-compile with Python (\d+\.\d+)", lock_text)
    python = image_python(dockerfile_text)
    if header is None or header[1] != python:
        problems.append(f"the lock is not compiled for the image's Python {python}")
    return problems


def test_the_lock_pins_every_runtime_dependency_exactly():
    assert lock_problems(PYPROJECT.read_text(), LOCK.read_text()) == []


def test_the_dockerfile_installs_from_the_lock():
    assert docker_problems(DOCKERFILE.read_text(), LOCK.read_text()) == []


def test_the_lock_says_how_to_regenerate_it():
    header = LOCK.read_text().split("\n\n", 1)[0]
    assert "pip-compile " in header and "--generate-hashes" in header and "pyproject.toml" in header
    assert "--output-file=requirements.lock" in header
    assert all(f"--extra={extra}" in header for extra in IMAGE_EXTRAS)


# ----- the checks catch what they are for -----------------------------------------------------


def _replace(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def _pin_line(lock: str, name: str) -> str:
    return next(line for line in lock.splitlines() if line.startswith(f"{name}=="))


@pytest.mark.parametrize(
    ("mutation", "expected"),
    [
        ("numpy outside its range", "outside the specifier"),
        ("numpy unpinned", "does not pin"),
        ("a range instead of a pin", "not an exact pin"),
        ("a hash dropped", "no hash"),
        ("a test tool locked", "does not ask for it at run time"),
        ("a dependency added to pyproject only", "does not pin"),
        ("the dask extra unpinned", "distributed"),
    ],
)
def test_lock_check_catches(mutation, expected):
    pyproject, lock = PYPROJECT.read_text(), LOCK.read_text()
    numpy = _pin_line(lock, "numpy")
    if mutation == "numpy outside its range":
        lock = _replace(lock, numpy, "numpy==1.25.2 \\")
    elif mutation == "numpy unpinned":
        lock = _replace(lock, numpy, "# numpy removed")
        lock = re.sub(r"^# numpy removed\n(    --hash=.*\n)+", "", lock, flags=re.MULTILINE)
    elif mutation == "a range instead of a pin":
        lock = _replace(lock, numpy, numpy.replace("==", ">="))
    elif mutation == "a hash dropped":
        lock = re.sub(r"^(tqdm==\S+) \\\n(    --hash=.*\n)+", r"\1\n", lock, flags=re.MULTILINE)
    elif mutation == "the dask extra unpinned":
        lock = re.sub(r"^distributed==\S+ \\\n(    --hash=.*\n)+", "", lock, flags=re.MULTILINE)
    elif mutation == "a test tool locked":
        lock += "pytest==8.3.0 \\\n    --hash=sha256:" + "0" * 64 + "\n    # via slosh (pyproject.toml)\n"
    elif mutation == "a dependency added to pyproject only":
        pyproject = _replace(pyproject, '    "numpy>=1.26",\n', '    "numpy>=1.26",\n    "sympy>=1.12",\n')
    problems = lock_problems(pyproject, lock)
    assert any(expected in p for p in problems), problems


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("install --require-hashes -r requirements.lock", "install -r requirements.lock", "--require-hashes"),
        ("pip install --no-deps .", "pip install .", "outside the lock"),
        ("FROM python:3.11-slim", "FROM python:3.12-slim", "image's Python 3.12"),
    ],
)
def test_docker_check_catches(old, new, expected):
    dockerfile = _replace(DOCKERFILE.read_text(), old, new)
    problems = docker_problems(dockerfile, LOCK.read_text())
    assert any(expected in p for p in problems), problems
