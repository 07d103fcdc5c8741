"""Benchmark: how fast ``pmctl app`` starts and how fast the tuner's page follows a slider.

Run from the repository root (needs ``pip install ".[app]"``, Playwright and Chromium):

    python benchmarks/app.py [--repeat 10] [--starts 3]

Measures, on this machine:

* start: from launching ``pmctl app`` to its first HTTP answer on ``/`` (the page), and
  to the first run shown in a headless Chromium;
* update: from a key press on the eta_gain slider (one step of its log scale) to the page
  showing the new run (status settled), in the browser; next to it the run's own time as
  the page reports it, and ``pmctl.simulate`` of the same loop in this process, so that the
  page's overhead is a ratio measured in the same run.

Scenario: the page's default, PBCNDO on plant C2 (controller on C), 10 N Coulomb, eq. 54,
10 s continuous, eta_gain near 50 N s/m. Times are medians; the load average is printed
before and after, since a shared machine makes them noisy.
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import statistics
import subprocess
import sys
import time
import urllib.request

from playwright.sync_api import sync_playwright

import pmctl
from pmctl.blocks.loops import paper_loop

CHROMIUM = os.environ.get("PMCTL_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def free_port():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start_server():
    port = free_port()
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "pmctl", "app", "--port", str(port)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://localhost:{port}/"
    while True:
        try:
            with urllib.request.urlopen(url, timeout=10) as response:
                response.read()
                return proc, url, time.perf_counter() - start, start
        except OSError:
            if proc.poll() is not None:
                raise RuntimeError("pmctl app stopped") from None
            time.sleep(0.02)


def status(tab):
    node = tab.locator("#pmctl-status")
    return (node.get_attribute("data-state"), int(node.get_attribute("data-request")),
            int(node.get_attribute("data-shown")), node.inner_text())


def wait_shown(tab, after):
    while True:
        try:
            state, request, shown, text = status(tab)
        except (TypeError, ValueError):
            state, request, shown, text = None, 0, 0, ""
        if state == "done" and request > after and shown == request:
            return request, text
        tab.wait_for_timeout(20)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=10, help="slider steps to time")
    parser.add_argument("--starts", type=int, default=3, help="server starts to time")
    args = parser.parse_args()
    print(f"{os.cpu_count()} cores; load average before: {os.getloadavg()}")
    first_answer, first_run = [], []
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        for _ in range(args.starts):
            proc, url, answered, launched = start_server()
            tab = browser.new_page(viewport={"width": 1400, "height": 1000})
            tab.goto(url)
            wait_shown(tab, 0)
            first_answer.append(answered)
            first_run.append(time.perf_counter() - launched)
            tab.close()
            proc.terminate()
            proc.wait()

        proc, url, _, _ = start_server()
        tab = browser.new_page(viewport={"width": 1400, "height": 1000})
        tab.goto(url)
        request, _ = wait_shown(tab, 0)
        handle = tab.locator(".bk-input-group", has=tab.locator(
            ".bk-slider-title", has_text="eta_gain")).locator(".noUi-handle")
        updates, runs, direct = [], [], []
        for i in range(args.repeat):
            start = time.perf_counter()
            handle.press("ArrowRight" if i % 2 == 0 else "ArrowLeft")
            request, text = wait_shown(tab, request)
            updates.append(time.perf_counter() - start)
            runs.append(float(re.search(r"done in ([0-9.]+) s", text).group(1)))
            eta = float(tab.locator(".bk-input-group", has=tab.locator(
                ".bk-slider-title", has_text="eta_gain")).locator(".bk-slider-value").inner_text())
            loop = paper_loop("pbcndo", "C2", eta_gain=eta)
            t0 = time.perf_counter()
            pmctl.simulate(loop, T=10.0)
            direct.append(time.perf_counter() - t0)
        proc.terminate()
        proc.wait()
        browser.close()

    median = statistics.median
    print(f"start: first HTTP answer      median {median(first_answer):.2f} s "
          f"(all: {', '.join(f'{t:.2f}' for t in first_answer)})")
    print(f"start: first run in the page  median {median(first_run):.2f} s")
    print(f"update: key press to new run shown  median {median(updates):.3f} s "
          f"(min {min(updates):.3f}, max {max(updates):.3f}) over {args.repeat} steps")
    print(f"        the run itself (page)       median {median(runs):.3f} s")
    print(f"        pmctl.simulate, same loop   median {median(direct):.3f} s")
    print(f"        update / simulate = {median(updates) / median(direct):.2f}")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
