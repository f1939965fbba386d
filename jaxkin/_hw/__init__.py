"""Real arms: the HEBI player (`hebi`), which sends a trajectory to an arm through
``hebi-py`` and logs what it did as a `Replay`, like the simulator's."""
