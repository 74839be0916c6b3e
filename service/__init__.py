"""motionsynth's HTTP front end, settings and command line."""
