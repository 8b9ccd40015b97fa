"""fgrl-spy: LCM's lcm-spy with this project's message classes, so every channel of a run decodes.

`make sim` builds the classes (lcm-gen --java, javac against the lcm wheel's lcm.jar)
into build/java/fgrl-lcmtypes.jar; this puts that jar on the CLASSPATH and starts the
wheel's lcm-spy with the arguments given (for example --lcm-url URL). It needs Java
(Debian: default-jre-headless, which `make sim` installs) and a display. On an mpudpm bus
(the project's private buses), which LCM's Java library does not speak, it relays the bus to
a udpm one on this host for lcm-spy (fgrl.logs.relay) and stops the relay when lcm-spy ends.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

from fgrl.logs.cli import lcm_tool
from fgrl.logs.relay import SPY_URL, is_multi_port
from fgrl.paths import REPO_ROOT
from fgrl.process import Child

TYPES_JAR = REPO_ROOT / "build" / "java" / "fgrl-lcmtypes.jar"


def bus_of(argv: list[str]) -> tuple[str | None, list[str]]:
    """(the bus lcm-spy's arguments name, or LCM_DEFAULT_URL, and the arguments without it)."""
    rest, url, k = [], os.environ.get("LCM_DEFAULT_URL"), 0
    while k < len(argv):
        a = argv[k]
        if a in ("-l", "--lcm-url") and k + 1 < len(argv):
            url, k = argv[k + 1], k + 2
            continue
        if a.startswith("--lcm-url="):
            url = a.split("=", 1)[1]
        else:
            rest.append(a)
        k += 1
    return url, rest


def spy_command(argv: list[str]) -> tuple[list[str], dict[str, str], list[str] | None]:
    """The lcm-spy command line, its environment, and the relay to run beside it (an mpudpm bus;
    else None)."""
    jar = os.environ.get("FGRL_TYPES_JAR", str(TYPES_JAR))
    if not os.path.isfile(jar):
        raise FileNotFoundError(f"{jar} is missing: run `make sim` (it builds the Java message classes)")
    if shutil.which("java") is None:
        raise FileNotFoundError(
            "java is not installed: apt-get install default-jre-headless (make sim does it as root)"
        )
    env = dict(os.environ)
    env["CLASSPATH"] = os.pathsep.join(p for p in (jar, env.get("CLASSPATH", "")) if p)
    url, rest = bus_of(argv)
    if not is_multi_port(url):
        return [lcm_tool("lcm-spy"), *argv], env, None
    env.pop("LCM_DEFAULT_URL", None)
    relay = [sys.executable, "-m", "fgrl.logs.relay", url, SPY_URL]
    return [lcm_tool("lcm-spy"), "--lcm-url", SPY_URL, *rest], env, relay


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] in (["-h"], ["--help"]):
        print(__doc__.strip())
        print("\nlcm-spy's own options follow (pass them to fgrl-spy):\n", flush=True)
    try:
        command, env, relay = spy_command(argv)
    except FileNotFoundError as exc:
        print(f"fgrl-spy: error: {exc}", file=sys.stderr)
        return 2
    if not env.get("DISPLAY") and argv[:1] not in (["-h"], ["--help"]):
        print(
            "fgrl-spy: error: no DISPLAY: lcm-spy is a window (on a headless machine: fgrl-log stats)", file=sys.stderr
        )
        return 2
    if argv[:1] in (["-h"], ["--help"]):  # lcm-spy's help exits 1; asking for help is no error
        subprocess.run(command, env=env)
        return 0
    if relay is None:
        os.execve(command[0], command, env)
    relaying = Child(relay)
    try:
        return subprocess.run(command, env=env).returncode
    except KeyboardInterrupt:
        return 130
    finally:
        relaying.stop()


if __name__ == "__main__":
    sys.exit(main())
