"""ObjectNav agents behind one interface: ``reset(episode)``, ``act(observation) -> action``."""
