"""Process facts read from /proc for the tests: the TCP sockets a process listens on (the
no-open-port tests), its parent, state and environment (the sweep fault tests), and ending a test's subprocess."""
import os
import signal


def ppid(pid: int) -> int | None:
    """Parent of process ``pid`` (None if it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return None


def state(pid: int) -> str:
    """State letter of process ``pid`` ("Z" zombie, ...; "X" if it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return "X"


def env_of(pid: int) -> dict:
    """Environment of process ``pid`` ({} if it is gone or not readable)."""
    try:
        with open(f"/proc/{pid}/environ", "rb") as f:
            raw = f.read().split(b"\0")
    except OSError:
        return {}
    return dict(x.decode(errors="replace").split("=", 1) for x in raw if b"=" in x)


def listening(pid="self") -> set[tuple[str, int]]:
    """(address, port) of every TCP socket process ``pid`` listens on."""
    inode_addr = {}
    for name in ("tcp", "tcp6"):
        try:
            with open(f"/proc/{pid}/net/{name}") as f:
                rows = f.read().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            p = row.split()
            if p[3] != "0A":                       # LISTEN
                continue
            hexip, hexport = p[1].rsplit(":", 1)
            if name == "tcp":
                ip = ".".join(str(int(hexip[i:i + 2], 16)) for i in (6, 4, 2, 0))
            else:
                ip = "::1" if hexip == "0" * 24 + "01000000" else f"v6:{hexip}"
            inode_addr[p[9]] = (ip, int(hexport, 16))
    out = set()
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return out
    for fd in fds:
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:[") and link[8:-1] in inode_addr:
            out.add(inode_addr[link[8:-1]])
    return out


def finish(proc, timeout: float = 600):
    """``proc.communicate(timeout)``; a process group still running after it is killed
    (the subprocesses of these tests start their own session)."""
    try:
        return proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
