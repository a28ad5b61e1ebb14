"""dptracker-console: the ground-station web page for the tracker node.

``bridge`` is the rclpy side (finds the node, relays its topics, calls its
services), ``server`` the aiohttp side (token check, the page, one WebSocket per
browser), ``protocol`` what travels between them and the page, ``main`` the
command line. The page itself is plain HTML/JS/CSS in ``static/``.
"""
