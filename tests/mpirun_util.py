"""Starting a child ``mpirun`` from a test: the environment it needs."""
from __future__ import annotations

import os


def child_mpirun_env() -> dict[str, str]:
    """The environment for a child ``mpirun``: oversubscription and loopback allowed, root allowed
    when running as root, and none of the pytest process's own job variables."""
    env = dict(os.environ, OMPI_MCA_rmaps_base_oversubscribe="1", OMPI_MCA_btl_tcp_if_include="lo")
    if os.geteuid() == 0:
        env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    for key in list(env):  # a child mpirun must not think it is a rank of the pytest process's job
        if key.startswith(("OMPI_COMM_WORLD", "PMIX_", "OMPI_MCA_ess", "OMPI_MCA_orte", "OMPI_MCA_pmix")):
            env.pop(key)
    return env
