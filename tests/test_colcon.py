"""colcon builds the package into the layout ``ros2 run`` resolves, and a node starts from it."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXECUTABLES = ("plant", "controller", "reference", "recorder", "replay", "optimiser", "exciter",
               "live", "sma-rig")


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    colcon = shutil.which("colcon") or str(Path(sys.executable).parent / "colcon")
    if not Path(colcon).exists():
        pytest.fail("colcon is not installed (scripts/setup.sh installs it)")
    base = tmp_path_factory.mktemp("ws")
    result = subprocess.run(
        [colcon, "--log-base", str(base / "log"), "build", "--base-paths", str(REPO / "src"),
         "--build-base", str(base / "build"), "--install-base", str(base / "install"),
         "--event-handlers", "console_cohesion-"],
        cwd=base, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    return base / "install"


def test_installed_layout_for_ros2_run(install):
    prefix = install / "sma_nodes"
    for name in EXECUTABLES:
        exe = prefix / "lib" / "sma_nodes" / name
        assert exe.is_file() and os.access(exe, os.X_OK), exe
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / "sma_nodes"
    assert marker.is_file()
    assert (prefix / "share" / "sma_nodes" / "package.xml").is_file()
    assert (prefix / "share" / "sma_nodes" / "foxglove" / "sma_rig.json").is_file()
    assert (install / "setup.bash").is_file()


def test_a_node_starts_from_the_install_space(install, domain):
    prefix = install / "sma_nodes"
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env = {**os.environ, "PYTHONPATH": f"{site}:{os.environ.get('PYTHONPATH', '')}",
           "AMENT_PREFIX_PATH": f"{prefix}:{os.environ.get('AMENT_PREFIX_PATH', '')}"}
    found = subprocess.run([sys.executable, "-c", "import ament_index_python as a; "
                            "print(a.get_package_prefix('sma_nodes'))"],
                           env=env, capture_output=True, text=True, timeout=60)
    assert found.stdout.strip() == str(prefix), found.stderr
    node = subprocess.Popen([str(prefix / "lib" / "sma_nodes" / "plant"), "--ros-args", "-r",
                             "__ns:=/colcon_test"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 120  # a loaded machine imports slowly
        output = b""
        while b"plant ready" not in output and time.monotonic() < deadline:
            line = node.stdout.readline()
            if not line:
                break
            output += line
        assert b"plant ready" in output, output.decode(errors="replace")
    finally:
        node.send_signal(signal.SIGTERM)
        assert node.wait(timeout=30) == 143  # 128 + SIGTERM, as every node and command
