"""The embedded ObjectNav simulator: scenes, procedural houses, ray-cast sensor, task and episodes."""
