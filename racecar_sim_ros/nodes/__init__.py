"""The ROS 2 layer: thin rclpy translators around the numerical core.

Nodes: ``sim_node``, ``filter_node`` (its screens: ``screen_jobs``), ``optimizer_node``,
``logger_bridge``, ``foxglove_bridge``; tools: ``suite``, ``recorder``, ``replay``. What they are
built on, once each, is the sub-package :mod:`.infra` (no node of its own).
"""
