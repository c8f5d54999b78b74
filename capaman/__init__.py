"""The ``capaman`` command: the one place that wires capaman_sim, optimize and validate together."""
