"""The Python client installs and imports alone: a fresh venv, ``pip install ./client``, and nothing of the
server comes with it (no pinocchio, viser, iceoryx2, FastAPI, numpy), nor the data extra's pandas and mcap."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest
from serve_process import REPO

#: What a laptop with only the client must not get: the server's stack, and the ``data`` extra.
ABSENT = ("pinocchio", "pin", "viser", "iceoryx2", "fastapi", "uvicorn", "numpy", "pandas", "mcap", "pyarrow")
CHECK = f"""
import importlib.metadata as md, importlib.util, json, sys
import wpconsole_client
from wpconsole_client import Console, ConsoleUnreachable
try:
    wpconsole_client.read_recording
    data = "importable"
except ModuleNotFoundError as exc:
    data = exc.name
try:
    Console("http://127.0.0.1:9").state()
    unreachable = None
except ConsoleUnreachable as exc:
    unreachable = exc.url
print(json.dumps({{
    "prefix": sys.prefix,
    "present": [m for m in {ABSENT!r} if importlib.util.find_spec(m) is not None],
    "distributions": sorted(d.metadata["Name"].lower() for d in md.distributions()),
    "data": data,
    "unreachable": unreachable,
    "methods": sorted(n for n in dir(Console) if not n.startswith("_")),
}}))
"""


@pytest.mark.timeout(600)
def test_the_client_installs_and_imports_in_a_fresh_venv_with_only_its_own_dependencies(tmp_path: Path) -> None:
    env_dir = tmp_path / "laptop"
    venv.EnvBuilder(with_pip=True, system_site_packages=False).create(env_dir)
    py = str(env_dir / "bin" / "python")
    # A copy of client/ as a fresh clone has it: setuptools builds in the source tree, and a build/ left there by an
    # earlier run could carry modules since removed.
    source = tmp_path / "client"
    shutil.copytree(REPO / "client", source, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__", ".*"))
    cmd = [py, "-m", "pip", "install", "-q", "--disable-pip-version-check", str(source)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=540, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run([py, "-c", CHECK], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout)
    print(out)
    assert Path(out["prefix"]) == env_dir and Path(sys.prefix) != env_dir  # the fresh venv, not the project's
    assert out["present"] == []
    assert {"wpconsole-client", "httpx", "websockets"} <= set(out["distributions"])
    assert out["data"] == "pandas"  # the reader needs the data extra, and says which package is missing
    assert out["unreachable"] == "http://127.0.0.1:9"
    assert {"state", "control", "stream", "settle", "wait_until", "record", "download", "sim_force"} <= set(
        out["methods"]
    )
