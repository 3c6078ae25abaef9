"""head_planner package."""
