"""The head: the shape-based controller's head step, the CPG baselines' central step, the head process.

head_planner.core is the plain-float controller core that the head and every module share.
"""
