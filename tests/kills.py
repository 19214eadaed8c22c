"""Kill a forked child at its k-th call of a chosen ``os`` function, to test what a kill -9 leaves."""

from __future__ import annotations

import os
import signal
from collections.abc import Callable

#: the os calls a writer commits with: a kill is injected before each one in turn
HOOKED = ("rename", "replace", "unlink", "symlink", "mkdir", "rmdir")


def killed_at(k: int, action: Callable[[], object], hooked: tuple[str, ...] = HOOKED) -> bool:
    """Run action in a forked child that SIGKILLs itself instead of making its k-th hooked call; True when it
    was killed, False when the action ended first (an AssertionError when the child failed another way)."""
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        code = 0
        try:
            calls = 0

            def hook(real):
                def call(*args, **kwargs):
                    nonlocal calls
                    calls += 1
                    if calls == k:
                        os.kill(os.getpid(), signal.SIGKILL)
                    return real(*args, **kwargs)
                return call

            for name in hooked:
                setattr(os, name, hook(getattr(os, name)))
            action()
        except BaseException:
            code = 3
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        assert os.WTERMSIG(status) == signal.SIGKILL
        return True
    assert os.WEXITSTATUS(status) == 0, "the child failed without being killed"
    return False
