"""`rapid demo --bridge`: a ROS client (roslibpy) subscribes to /joint_states during the job and
receives them at >= 10 Hz while the arm moves, and publishing /rapid/stop stops the job."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

roslibpy = pytest.importorskip("roslibpy")


@pytest.mark.timeout(240)
def test_joint_states_during_a_demo_run_and_stop_from_ros(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "200"}
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rapid.cli",
            "demo",
            "--out",
            str(out),
            "--steps",
            "s02",
            "--bridge",
            "0",
            "--no-progress",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: list[str] = []
    url = None
    assert p.stdout is not None
    for line in p.stdout:
        lines.append(line)
        m = re.search(r"bridge: ws://127\.0\.0\.1:(\d+)", line)
        if m:
            url = int(m.group(1))
            break
    assert url is not None, "".join(lines)
    threading.Thread(target=lambda: lines.extend(p.stdout), daemon=True).start()
    ros = roslibpy.Ros(host="127.0.0.1", port=url)
    ros.run(timeout=10)
    try:
        stamps: list[float] = []
        positions: list[tuple] = []

        def on_message(msg) -> None:
            stamps.append(time.monotonic())
            positions.append(tuple(msg["position"]))

        topic = roslibpy.Topic(ros, "/joint_states", "sensor_msgs/msg/JointState")
        topic.subscribe(on_message)
        deadline = time.monotonic() + 60
        # wait until the arm has moved (the scan), then measure over a second and a half
        while len(set(positions)) < 3 and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.05)
        n0, t0 = len(stamps), time.monotonic()
        time.sleep(1.5)
        rate = (len(stamps) - n0) / (time.monotonic() - t0)
        topic.unsubscribe()
        assert p.poll() is None, "the job ended before the measurement"
        assert rate >= 10.0, f"{rate:.1f} Hz"
        assert len(set(positions)) >= 3  # live states, not one repeated snapshot
        stop = roslibpy.Topic(ros, "/rapid/stop", "std_msgs/msg/Empty")
        stop.advertise()
        stop.publish(roslibpy.Message({}))
        assert p.wait(120) == 1, "".join(lines)  # stopped, not completed
    finally:
        ros.close()
        if p.poll() is None:
            p.kill()
    report = json.loads((out / "report.json").read_text())
    assert report["runs"][-1]["status"] == "stopped"
    assert report["not_removed"], "the job was stopped before the end of the step"
