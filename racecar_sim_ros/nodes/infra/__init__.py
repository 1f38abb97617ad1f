"""What the nodes are built on, once each (no node of its own):

``runner`` (every executable's main: init, spin, clean stop, start-up errors in one line),
``worker`` (long requests off the executor: queue or supersede, cancel, shutdown), ``params``
(parameters validated on-set, applied post-set), ``param_checks`` (the one range refusal),
``shared`` (the car as parameters, the measured voltage from filter_node's estimates),
``conversions`` (messages <-> core types), ``qos`` (the topic contract's delivery as rclpy QoS),
``delivery`` (sender-side counts, the short DDS lease), ``handoff`` (receiver-side sequence
ledger), ``recording`` (MCAP of what a node publishes), ``service_call`` (the client side of a
service call), ``processes`` (stopping child processes).
"""
