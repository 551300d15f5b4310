"""Headless Chromium for the tests: find it (installing Debian's package
when missing, as root with apt-get), open a page and report what a reader
would see, over the DevTools protocol on a pipe (--remote-debugging-pipe:
JSON messages ending in NUL on fds 3 and 4, so no websocket client is
needed)."""
from __future__ import annotations

import json
import os
import select
import shutil
import subprocess
import sys
import tempfile
import time

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage"]
INSTALL_TIMEOUT_S = 900       # apt-get update and install together
#: as .ci/run: headless Chromium needs none of the recommended GL, printing
#: and notification packages; wait for a dpkg lock another apt holds
APT_INSTALL = ["apt-get", "install", "-y", "-q", "--no-install-recommends", "-o", "DPkg::Lock::Timeout=300",
               "chromium"]


def find_chromium() -> tuple[str | None, str]:
    """(path, "") or (None, why not)."""
    for name in ("chromium", "chromium-browser"):
        p = shutil.which(name)
        if p:
            return p, ""
    if os.geteuid() != 0 or not shutil.which("apt-get"):
        return None, "chromium is not installed, and installing it needs root and apt-get"
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    deadline = time.monotonic() + INSTALL_TIMEOUT_S
    try:
        for cmd in (["apt-get", "update", "-q"], APT_INSTALL):
            r = subprocess.run(cmd, capture_output=True, text=True, env=env,
                               timeout=max(1.0, deadline - time.monotonic()))
            if r.returncode:
                last = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["no output"]
                return None, f"{' '.join(cmd[:2])} failed: {last[0]}"
    except (OSError, subprocess.TimeoutExpired) as e:
        return None, f"installing chromium failed: {e}"
    p = shutil.which("chromium")
    return (p, "") if p else (None, "apt-get installed no chromium binary")


class _Pipe:
    def __init__(self, proc, wfd, rfd):
        self.proc, self.wfd, self.rfd = proc, wfd, rfd
        self.buf = b""
        self.next_id = 0
        self.events: list[dict] = []

    def send(self, method, params=None, session=None, timeout=60.0):
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.wfd, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            m = self._read(deadline)
            if m.get("id") == self.next_id:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})
            self.events.append(m)

    def wait_event(self, method, timeout=60.0):
        deadline = time.monotonic() + timeout
        for m in self.events:
            if m.get("method") == method:
                return m
        while True:
            m = self._read(deadline)
            self.events.append(m)
            if m.get("method") == method:
                return m

    def _read(self, deadline):
        while b"\0" not in self.buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no answer from chromium")
            r, _, _ = select.select([self.rfd], [], [], left)
            if r:
                d = os.read(self.rfd, 1 << 16)
                if not d:
                    raise RuntimeError("chromium closed its DevTools pipe")
                self.buf += d
        msg, self.buf = self.buf.split(b"\0", 1)
        return json.loads(msg)


def inspect_page(chromium: str, url: str, timeout: float = 90.0) -> dict:
    """Open url in a fresh headless Chromium; returns {"errors": console
    errors and uncaught exceptions, "requests": URLs fetched,
    "images": [(complete, naturalWidth, naturalHeight, alt)], "rects": [(x, y, width,
    height)] of each image as laid out, "svgs": n,
    "text": the body's text}."""
    to_child_r, to_child_w = os.pipe()
    from_child_r, from_child_w = os.pipe()
    profile = tempfile.mkdtemp(prefix="mv-chromium-")

    # the child's fd 3 reads commands, fd 4 writes answers: a small Python
    # shim puts the pipes there and execs Chromium
    shim = ("import os, sys; a, b = int(sys.argv[1]), int(sys.argv[2]); "
            "a, b = os.dup(a), os.dup(b); os.dup2(a, 3); os.dup2(b, 4); "
            "os.set_inheritable(3, True); os.set_inheritable(4, True); "
            "os.execv(sys.argv[3], sys.argv[3:])")
    proc = subprocess.Popen([sys.executable, "-c", shim, str(to_child_r), str(from_child_w), chromium, *FLAGS,
                             f"--user-data-dir={profile}", "--remote-debugging-pipe", "about:blank"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            pass_fds=(to_child_r, from_child_w))
    os.close(to_child_r)
    os.close(from_child_w)
    cdp = _Pipe(proc, to_child_w, from_child_r)
    try:
        tid = cdp.send("Target.createTarget", {"url": "about:blank"}, timeout=timeout)["targetId"]
        sid = cdp.send("Target.attachToTarget", {"targetId": tid, "flatten": True})["sessionId"]
        for m in ("Runtime.enable", "Log.enable", "Network.enable", "Page.enable"):
            cdp.send(m, session=sid)
        cdp.send("Page.navigate", {"url": url}, session=sid, timeout=timeout)
        cdp.wait_event("Page.loadEventFired", timeout=timeout)
        ev = cdp.send("Runtime.evaluate", {"returnByValue": True, "expression": (
            "JSON.stringify({images: Array.from(document.images).map(i => [i.complete, i.naturalWidth, "
            "i.naturalHeight, i.alt]), rects: Array.from(document.images).map(i => {const r = "
            "i.getBoundingClientRect(); return [r.x, r.y, r.width, r.height];}), "
            "svgs: document.querySelectorAll('svg').length, "
            "text: document.body.innerText})")}, session=sid)
        page = json.loads(ev["result"]["value"])
        errors, requests = [], []
        for m in cdp.events:
            p = m.get("params", {})
            if m.get("method") == "Runtime.exceptionThrown":
                errors.append(p.get("exceptionDetails", {}).get("text", "exception"))
            elif m.get("method") == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                errors.append(str(p.get("args")))
            elif m.get("method") == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                errors.append(p["entry"].get("text", ""))
            elif m.get("method") == "Network.requestWillBeSent":
                requests.append(p.get("request", {}).get("url", ""))
        try:
            cdp.send("Browser.close", timeout=10)
        except (RuntimeError, TimeoutError):
            pass
        return {"errors": errors, "requests": requests, **page}
    finally:
        os.close(to_child_w)
        os.close(from_child_r)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        shutil.rmtree(profile, ignore_errors=True)
