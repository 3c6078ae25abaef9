"""The launcher: `snake launch` and `snake trial --mode`, its process graph, and `snake demo`."""
