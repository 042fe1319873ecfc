"""Scenarios, offline runners, ROS graph bringup, reports and plots."""
