"""Run one service of a secure stack where only its own credentials exist (Linux namespaces, no privilege needed).

    python -m services.launcher.isolation --hide CREDS --hide CA --keep CREDS/vision -- python -m services.cli vision …

The process gets its own user, mount and PID namespaces: every --hide folder is an empty tmpfs there, except the
--keep folder, bound back in at its own path; /proc shows only the service's own processes (so no other process's
/proc/<pid>/root leads back to the hidden folders); the mounts are locked (a second user namespace), so even a
root inside cannot unmount them; and the service is not dumpable (no other process of the user can read its memory
or its /proc files). A `python -m MODULE` command runs in this process (exec would make it dumpable again), any
other command is exec'd. The first line on stdout says what was isolated, or why nothing could be (a kernel without
unprivileged user namespaces): the service then runs as before, able to read every role's files.

Who signals this process signals the service: SIGTERM, SIGINT and SIGHUP are passed on; the service dies with it.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import runpy
import signal
import sys
from pathlib import Path

CLONE_NEWNS, CLONE_NEWUSER, CLONE_NEWPID = 0x00020000, 0x10000000, 0x20000000
MS_NOSUID, MS_NODEV, MS_NOEXEC, MS_BIND, MS_REC, MS_PRIVATE = 2, 4, 8, 4096, 16384, 1 << 18
PR_SET_PDEATHSIG, PR_SET_DUMPABLE = 1, 4
_libc = ctypes.CDLL(None, use_errno=True)


def _check(result: int, what: str) -> None:
    if result != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"{what}: {os.strerror(err)}")


def _mount(source: str | None, target: str | Path, fstype: str | None, flags: int, data: str | None = None) -> None:
    enc = lambda s: None if s is None else str(s).encode()  # noqa: E731
    _check(_libc.mount(enc(source), enc(target), enc(fstype), ctypes.c_ulong(flags), enc(data)), f"mount {target}")


def _own_user_namespace(flags: int) -> None:
    """unshare(CLONE_NEWUSER | flags), keeping our uid and gid inside."""
    uid, gid = os.getuid(), os.getgid()
    _check(_libc.unshare(CLONE_NEWUSER | flags), "unshare")
    Path("/proc/self/setgroups").write_text("deny")
    Path("/proc/self/uid_map").write_text(f"{uid} {uid} 1")
    Path("/proc/self/gid_map").write_text(f"{gid} {gid} 1")


def hide(hidden: list[Path], keep: Path | None) -> None:
    """In a new mount namespace (this process, already in its own user namespace): each of `hidden` becomes an
    empty tmpfs, `keep` (inside one of them) is bound back at its own path."""
    _mount(None, "/", None, MS_REC | MS_PRIVATE)
    keep_fd = os.open(keep, os.O_PATH | os.O_DIRECTORY) if keep is not None else None
    try:
        for folder in hidden:
            _mount("tmpfs", folder, "tmpfs", MS_NOSUID | MS_NODEV | MS_NOEXEC, "mode=0700,size=64k")
            if keep is not None and folder in keep.parents:
                inside = folder / keep.relative_to(folder)
                inside.mkdir(mode=0o700, parents=True)
                _mount(f"/proc/self/fd/{keep_fd}", inside, None, MS_BIND | MS_REC)
    finally:
        if keep_fd is not None:
            os.close(keep_fd)


def _run(command: list[str]) -> None:
    """Run `command` here when it is `python -m MODULE …` (this process stays undumpable), else exec it."""
    if len(command) >= 3 and Path(command[0]).name.startswith("python") and command[1] == "-m":
        sys.argv = [command[2], *command[3:]]
        try:
            runpy.run_module(command[2], run_name="__main__", alter_sys=True)
        except SystemExit as e:
            code = e.code
            sys.stdout.flush()
            os._exit(code if isinstance(code, int) else (0 if code is None else 1))
        sys.stdout.flush()
        os._exit(0)
    os.execvp(command[0], command)


def _wait_for(child: int) -> int:
    """Pass signals on to the child and return its exit status, shell-style (128 + signal when killed)."""
    for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(s, lambda sig, _frame: os.kill(child, sig))
    while True:
        try:
            _, status = os.waitpid(child, 0)
            break
        except InterruptedError:
            continue
    return os.waitstatus_to_exitcode(status) if os.WIFEXITED(status) else 128 + os.WTERMSIG(status)


def isolate(hidden: list[Path], keep: Path | None) -> int | None:
    """Set up the namespaces; None in the service's own process (pid 1 of its namespace), the service's exit
    status in the outer process once it ends; OSError when the kernel refuses."""
    _own_user_namespace(CLONE_NEWNS | CLONE_NEWPID)
    hide(hidden, keep)
    child = os.fork()
    if child:
        _check(_libc.prctl(PR_SET_DUMPABLE, 0, 0, 0, 0), "prctl(DUMPABLE)")
        return _wait_for(child)
    try:
        _check(_libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0), "prctl(PDEATHSIG)")
        _mount("proc", "/proc", "proc", MS_NOSUID | MS_NODEV | MS_NOEXEC)
        _own_user_namespace(CLONE_NEWNS)  # copied into a less privileged namespace, the mounts above are locked
        _check(_libc.prctl(PR_SET_DUMPABLE, 0, 0, 0, 0), "prctl(DUMPABLE)")
    except OSError as e:
        print(f"isolation: failed in the service's namespace ({e}); not starting", flush=True)
        os._exit(1)
    return None


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hide", type=Path, action="append", default=[], help="a folder to show empty (repeat)")
    parser.add_argument("--keep", type=Path, default=None, help="the one folder inside them to show")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- then the command")
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    hidden = [p.resolve() for p in args.hide if p.exists()]
    keep = args.keep.resolve() if args.keep is not None else None
    try:
        status = isolate(hidden, keep)
    except OSError as e:
        print(f"isolation: unavailable ({e}): this process can read every file of {', '.join(map(str, hidden))}",
              flush=True)
        status = None
    else:
        if status is None:
            print(f"isolation: of {', '.join(map(str, hidden))} only {keep or 'nothing'} is visible here "
                  "(own user, mount and PID namespaces; not dumpable)", flush=True)
    if status is not None:
        sys.exit(status)
    _run(command)


if __name__ == "__main__":
    main()
