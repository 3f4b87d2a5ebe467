"""Connecting to Ray: a local instance started (and shut down) for one command, or an existing
cluster joined (and left running). Workers get the rendering environment of the driver."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

INSTALL_HINT = "install the ray extra: pip install 'robo-asym[ray]' (make setup installs it)"
WORKER_ENV_KEYS = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "MUJOCO_EGL_DEVICE_ID", "LP_NUM_THREADS", "RAY_CHDIR_TO_TRIAL_DIR")
"""Environment variables each Ray worker inherits from the driver: the rendering backend and device, and
(set by ``robo-asym sweep``) whether Tune moves a trial into its own directory. A local Ray's workers would
inherit them anyway; a joined cluster's workers get only these."""


def require_ray() -> Any:
    """The ``ray`` module, or a clear error naming the extra that provides it."""
    try:
        import ray
    except ImportError as e:
        raise ImportError(f"this command needs Ray, which is not installed; {INSTALL_HINT}") from e
    return ray


def check_address(address: str | None) -> str | None:
    """``None`` (start a local Ray), ``auto`` or ``HOST:PORT`` (join a running cluster)."""
    if address is None or address == "auto":
        return address
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"--ray-address must be 'auto' or HOST:PORT (e.g. 127.0.0.1:6379), got {address!r}")
    return address


def worker_env() -> dict[str, str]:
    """The driver's :data:`WORKER_ENV_KEYS`, for ``runtime_env``: every worker renders the same way."""
    return {k: os.environ[k] for k in WORKER_ENV_KEYS if k in os.environ}


@contextlib.contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[Any]:
    """Ray, initialised for the body of the ``with``.

    ``address=None`` starts a local instance with ``num_cpus`` CPUs (default: the machine's) and
    shuts it down at the end; ``auto`` / ``HOST:PORT`` joins a cluster and only disconnects from it.
    If this process is already connected (a test's or a notebook's session), that session is used
    and left as it was."""
    ray = require_ray()
    address = check_address(address)
    if ray.is_initialized():
        yield ray
        return
    kwargs: dict[str, Any] = {"runtime_env": {"env_vars": worker_env()}, "log_to_driver": False}
    if address is None:
        # "local": a new instance even where `ray start` left a cluster running on this machine
        kwargs.update(address="local", num_cpus=num_cpus, include_dashboard=False)
    else:
        kwargs.update(address=address)
    ray.init(**kwargs)
    try:
        yield ray
    finally:
        ray.shutdown()
