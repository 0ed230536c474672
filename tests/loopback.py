"""Commands run inside a network namespace of their own with only loopback up, so that Ray
binds to 127.0.0.1 and can send nothing elsewhere, not even to this machine's own address.
Used by the Ray tests and benchmarks."""
import shlex
import shutil
import subprocess


def in_loopback_namespace(argv):
    """argv wrapped to run in such a namespace (`unshare -n`, then `ip link set lo up`); None
    where one cannot be made (no unshare/ip, or not allowed: it needs root)."""
    if not (shutil.which("unshare") and shutil.which("ip")):
        return None
    probe = subprocess.run(["unshare", "-n", "ip", "link", "set", "lo", "up"], capture_output=True)
    if probe.returncode != 0:
        return None
    return ["unshare", "-n", "sh", "-c", "ip link set lo up && exec " + " ".join(shlex.quote(a) for a in argv)]
