"""Config of runs on a Ray cluster."""

from __future__ import annotations

from dataclasses import dataclass


# ------------------------------------------------------------------------------------ distributed
@dataclass(frozen=True)
class RayConfig:
    """``dipp eval --ray`` and ``dipp dataset build --ray``: where the work runs on a Ray cluster.
    Not a paper setting: it changes how the work is spread, never what it computes (README, Running
    on a cluster)."""

    address: str | None = None  # None: a local Ray on this machine; "auto" or "ray://host:port": a cluster
    actors: int | None = None  # worker actors, one CPU each; None: one per CPU the cluster offers
    max_retries: int = 2  # reruns of a task lost with its worker or node, before it counts as failed
    shared_fs: bool = False  # the workers read the checkpoint and scenes at the driver's paths (not shipped)
    num_cpus: int | None = None  # CPUs of a local Ray (None: the machine's); ignored with an address

    def __post_init__(self) -> None:
        for name in ("actors", "num_cpus"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
                raise ValueError(f"RayConfig.{name} must be a positive integer or None, got {v!r}")
        if isinstance(self.max_retries, bool) or not isinstance(self.max_retries, int) or self.max_retries < 0:
            raise ValueError(f"RayConfig.max_retries must be an integer >= 0, got {self.max_retries!r}")
        if self.address is not None and not str(self.address).strip():
            raise ValueError("RayConfig.address must be None, 'auto' or a cluster address, not empty")
