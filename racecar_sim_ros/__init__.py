"""racecar_sim_ros: longitudinal race-car simulation with ROS 2 nodes and a command line tool.

The package is in layers; each imports only the layers above it in this list (test/project/test_layers.py
walks every import and fails on a cycle or an upward edge):

1. ``model``     car parameters and units, the compiled model, runs and batches, the error root,
                 the JSON encoding, the published figures;
2. ``measured``  the one measured voltage-series type: validation, uncertainty, alignment, supply;
3. ``logs``      the topic and type contract, stamps, MCAP reading and writing, logger-file import;
4. ``analysis``  sensitivity (one module per method), optimisation (one module per method),
                 calibration, executors, measured-vs-simulated numbers;
5. ``plots``     every figure (Agg backend only);
6. ``nodes``     rclpy translators, one conversions module (messages <-> core types);
7. ``app``       the main job;
8. ``cli``       the one ``racecar_sim`` entry, one module per subcommand; nothing imports it.

Layers 1-5 import no ROS. A module stays under 800 lines, a function under 100 (numba kernels aside).
"""

__version__ = "0.1.0"
