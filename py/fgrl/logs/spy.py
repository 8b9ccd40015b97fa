"""fgrl-spy: LCM's lcm-spy with this project's message classes, so every channel of a run decodes.

`make sim` builds the classes (lcm-gen --java, javac against the lcm wheel's lcm.jar)
into build/java/fgrl-lcmtypes.jar; this puts that jar on the CLASSPATH and starts the
wheel's lcm-spy with the arguments given (for example --lcm-url URL). It needs Java
(Debian: default-jre-headless, which `make sim` installs) and a display.
"""

from __future__ import annotations

import os
import shutil
import sys

from fgrl.logs.cli import lcm_tool
from fgrl.paths import REPO_ROOT

TYPES_JAR = REPO_ROOT / "build" / "java" / "fgrl-lcmtypes.jar"


def spy_command(argv: list[str]) -> tuple[list[str], dict[str, str]]:
    """The lcm-spy command line and environment (for the launcher and for tests)."""
    jar = os.environ.get("FGRL_TYPES_JAR", str(TYPES_JAR))
    if not os.path.isfile(jar):
        raise FileNotFoundError(f"{jar} is missing: run `make sim` (it builds the Java message classes)")
    if shutil.which("java") is None:
        raise FileNotFoundError(
            "java is not installed: apt-get install default-jre-headless (make sim does it as root)"
        )
    env = dict(os.environ)
    env["CLASSPATH"] = os.pathsep.join(p for p in (jar, env.get("CLASSPATH", "")) if p)
    return [lcm_tool("lcm-spy"), *argv], env


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] in (["-h"], ["--help"]):
        print(__doc__.strip())
        print("\nlcm-spy's own options follow (pass them to fgrl-spy):\n", flush=True)
    try:
        command, env = spy_command(argv)
    except FileNotFoundError as exc:
        print(f"fgrl-spy: error: {exc}", file=sys.stderr)
        return 2
    if not env.get("DISPLAY") and argv[:1] not in (["-h"], ["--help"]):
        print(
            "fgrl-spy: error: no DISPLAY: lcm-spy is a window (on a headless machine: fgrl-log stats)", file=sys.stderr
        )
        return 2
    os.execve(command[0], command, env)


if __name__ == "__main__":
    sys.exit(main())
