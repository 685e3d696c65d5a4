"""`ropetwin serve` as a real process (URLs printed, REST up, clean exit on Ctrl-C, token when
bound off loopback) and `ropetwin record` writing a Rerun recording (read back with rerun's
own reader)."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from typer.testing import CliRunner

from app.cli import app as cli_app
from core.data.store import Dataset
from tests.rrd_reader import assert_demo_recording


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(args: list[str]) -> tuple[subprocess.Popen, dict[str, str]]:
    exe = Path(sys.executable).with_name("ropetwin")
    proc = subprocess.Popen(
        [str(exe), "serve", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    seen: dict[str, str] = {}
    lines = []
    end = time.monotonic() + 90
    while time.monotonic() < end and "ctrl" not in seen:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if m := re.search(r"inspector \(viser\): (\S+)", line):
            seen["viser"] = m.group(1)
        if m := re.search(r"REST API:\s+(\S+)/api", line):
            seen["api"] = m.group(1)
        if m := re.search(r"write token:\s+(\S+)", line):
            seen["token"] = m.group(1)
        if "Ctrl-C" in line:
            seen["ctrl"] = "1"
    assert "ctrl" in seen, "".join(lines)
    return proc, seen


def test_serve_prints_urls_and_stops_on_ctrl_c(dataset: Path) -> None:
    port, api_port = _free_port(), _free_port()
    proc, seen = _start([str(dataset), "--port", str(port), "--api-port", str(api_port)])
    try:
        assert seen["api"] == f"http://127.0.0.1:{api_port}"
        assert seen["viser"].startswith("http://127.0.0.1:")
        assert "token" not in seen  # loopback: no token needed
        assert httpx.get(f"{seen['api']}/api/health", timeout=10).json()["status"] == "ok"
        page = httpx.get(seen["viser"], timeout=10)
        assert page.status_code == 200 and "<html" in page.text.lower()
        proc.send_signal(signal.SIGINT)
        # A hung stop is the server's own to report: past 25 s it dumps every thread's stack
        # and exits 1. Here only a generous backstop (a loaded machine is slow, not hung).
        rc = proc.wait(timeout=300)
        rest = proc.stdout.read()
        assert rc == 0, rest[-6000:]
        assert "stopping ..." in rest and "Timeout (" not in rest, rest[-6000:]
        with pytest.raises(httpx.TransportError):  # the port is closed: it really stopped
            httpx.get(f"{seen['api']}/api/health", timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_off_loopback_binds_need_a_write_token() -> None:
    # Decided before binding (tests bind 127.0.0.1 only); the REST side is test_rest's.
    from app.launch import write_token

    assert write_token("127.0.0.1", None) is None and write_token("localhost", None) is None
    for host in ("0.0.0.0", "192.168.1.5"):
        with pytest.raises(ValueError, match=f"refusing to serve on {host} without a write token"):
            write_token(host, None)
    t1, t2 = write_token("0.0.0.0", "generate"), write_token("192.168.1.5", "generate")
    assert t1 and t2 and t1 != t2 and len(t1) >= 16
    assert write_token("0.0.0.0", "given") == "given"


def test_serve_refuses_an_off_loopback_bind_without_token(dataset: Path) -> None:
    r = CliRunner().invoke(cli_app, ["serve", str(dataset), "--host", "0.0.0.0"])
    assert r.exit_code == 2  # refused before anything binds
    text = " ".join(r.output.split())
    assert "without a write token" in text and "--token generate" in text


def test_serve_refuses_a_folder_without_dataset(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli_app, ["serve", str(tmp_path)])
    assert r.exit_code != 0 and "dataset.json" in r.output


def test_record_writes_a_rerun_recording(dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "demo.rrd"
    r = CliRunner().invoke(
        cli_app, ["record", "demo_000", "--dataset", str(dataset), "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    assert_demo_recording(out, Dataset.open(dataset).demo("demo_000"))
