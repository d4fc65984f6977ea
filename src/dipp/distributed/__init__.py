"""Spreading evaluation and dataset builds past one machine (Ray, the optional ``ray`` extra).

Nothing here is imported unless a run asks for Ray: ``dipp.distributed.ray_pool``.
"""
