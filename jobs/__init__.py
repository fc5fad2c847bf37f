"""Job entry points: config -> workflow -> output. Each runs as ``labelformer <job>`` or ``python -m jobs.<job>``."""
