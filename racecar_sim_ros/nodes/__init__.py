"""The ROS 2 layer: thin rclpy translators around the numerical core.

Nodes: ``sim_node``, ``filter_node``, ``optimizer_node``; tools: ``suite``, ``recorder``,
``replay``, ``service_call``. What they share, once each: ``conversions`` (messages <-> core
types), ``qos`` (the topic contract's delivery as rclpy QoS), ``recording`` (MCAP of what a node
publishes), ``runner`` (main(): init, spin, clean stop), ``processes`` (stopping child
processes), ``shared`` (car parameters, the measured voltage from filter_node's estimates).
"""
