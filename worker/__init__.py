"""rq job functions, the Redis storage layout, and the fan-out/fan-in of a synthesis.

Nothing here knows HTTP. The service enqueues through :mod:`worker.fanout` and reads
through :mod:`worker.storage`; ``motionsynth worker`` runs :mod:`worker.main`.
"""
