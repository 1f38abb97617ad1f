"""What the nodes are built on (no node of its own): the worker that runs long requests off the
executor, the parameter rules, and (after the move) the runner, QoS, delivery and recording helpers."""
