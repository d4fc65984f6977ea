"""Pure geometry below the simulator and the agent stack: grid placements (``grid``) and geodesic
distances by fast marching (``geodesic``)."""
