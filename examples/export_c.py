"""Export, build and replay the C solver.

``corridor-nmpc export-c`` writes a self-contained C solver of the improved NMPC (here with a
short horizon, so that it compiles in seconds); ``make`` builds it with the system C compiler and
``make test`` replays the episode recorded from the Python controller, to 1e-6 N·m. Needs a C
compiler and make; the directory is temporary unless one is given.
"""

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from corridor_nmpc.cli import main as corridor_nmpc


def main(out: Path) -> int:
    if shutil.which("make") is None or shutil.which("cc") is None and shutil.which("gcc") is None:
        print("needs make and a C compiler")
        return 1
    status = corridor_nmpc(["export-c", "--variant", "improved", "--out", str(out),
                            "--prediction-horizon", "5", "--steps", "40"])
    if status != 0:
        return status
    subprocess.run(["make", "-s", "-C", str(out)], check=True)
    test = subprocess.run(["make", "-s", "-C", str(out), "test"], capture_output=True, text=True, check=True)
    print(test.stdout.strip())
    return 0


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="nmpc_export_")) / "c"
    sys.exit(main(out))
