"""The ROS graph as processes: the supervisor, the domain, the graph description, the sim run (docs/architecture.md)."""
