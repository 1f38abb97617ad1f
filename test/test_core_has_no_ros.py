"""The numerical core imports no ROS: every core module loads without rclpy or any *_msgs."""
import subprocess
import sys
from pathlib import Path

CORE = Path(__file__).resolve().parents[1] / "racecar_sim_ros" / "core"


def test_core_imports_no_ros():
    mods = sorted(p.stem for p in CORE.glob("*.py") if p.stem != "__init__")
    code = ("import sys\n" + "".join(f"import racecar_sim_ros.core.{m}\n" for m in mods) +
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py') "
            "or m.split('.')[0].endswith('_msgs') or m.split('.')[0].endswith('_interfaces'))\n"
            "print(','.join(bad))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=CORE.parents[1])
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "", f"core modules imported ROS: {p.stdout}"
    assert len(mods) >= 12
