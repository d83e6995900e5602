"""Offline evaluation of build bags: the paper's tables and figures (ROS-free: no rclpy).

:func:`waam_tools.report.bags.load_build` reads one build bag;
:func:`waam_tools.report.evaluate.evaluate` computes the figures of Section IV and
:func:`waam_tools.report.evaluate.write_report` writes them as Markdown, JSON and PNG.
``analysis`` computes, ``text`` writes the JSON and Markdown, ``plots`` draws the PNGs;
``evaluate`` holds the entry points and ``waam evaluate``.
"""
