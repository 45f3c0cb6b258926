"""colcon builds the package into the layout ``ros2 run`` resolves, a node starts from it, and
``colcon test`` runs the package's own test/ (the ament linters, the executables' smoke test)."""

import os
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXECUTABLES = ("plant", "controller", "reference", "recorder", "replay", "optimiser", "exciter",
               "live", "sma-rig")


# the package's test/, as ros2 pkg create writes it (the linters) and its smoke test
PACKAGE_TESTS = {"test_flake8", "test_pep257", "test_copyright", "test_every_executable_starts",
                 "test_the_install_holds_every_console_script"}


def colcon_executable() -> str:
    colcon = shutil.which("colcon") or str(Path(sys.executable).parent / "colcon")
    if not Path(colcon).exists():
        pytest.fail("colcon is not installed (scripts/setup.sh installs it)")
    return colcon


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    colcon = colcon_executable()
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
    site = next((prefix / "lib").glob("python3*/site-packages"))
    assert (site / "sma_nodes" / "nodes" / "fastdds.xml").is_file()  # discovery_profile's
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


def test_colcon_test_runs_the_package_tests_and_they_pass(install, domain):
    """``colcon test`` on the build above (its own build, install and result bases, not
    ros_ws/'s) runs test/; ``colcon test-result`` passes, and the JUnit files pytest wrote
    name every linter and smoke test case, none failed, errored or skipped."""
    colcon = colcon_executable()
    base = install.parent
    results = base / "test_results"
    tested = subprocess.run(
        [colcon, "--log-base", str(base / "log"), "test", "--base-paths", str(REPO / "src"),
         "--build-base", str(base / "build"), "--install-base", str(install),
         "--test-result-base", str(results), "--event-handlers", "console_cohesion-"],
        cwd=base, capture_output=True, text=True, timeout=600)
    assert tested.returncode == 0, tested.stdout + tested.stderr
    report = subprocess.run([colcon, "test-result", "--test-result-base", str(results), "--all",
                             "--verbose"], cwd=base, capture_output=True, text=True, timeout=60)
    assert report.returncode == 0, report.stdout + report.stderr
    outcomes = {}
    for junit in results.rglob("*.xml"):
        for case in ET.parse(junit).iter("testcase"):
            outcomes[case.get("name")] = [child.tag for child in case
                                          if child.tag in ("failure", "error", "skipped")]
    assert set(outcomes) >= PACKAGE_TESTS, sorted(outcomes)
    assert not any(outcomes.values()), outcomes
