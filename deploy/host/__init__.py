"""What a push runs on the robot's hosts: the pyinfra deploy (ops.py) and the host-side release switch (hostctl.py)."""
