"""Rig configurations, bringup, MCAP recorder, replay, analysis and the ehas command line."""
