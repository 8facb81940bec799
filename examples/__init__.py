"""Examples of using quadsim as a library: a plug-in controller and a notebook-style script."""
