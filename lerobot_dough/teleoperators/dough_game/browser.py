"""Flags for driving the game in headless Chromium (tests, the docs screenshot).

Without the background-networking flags Chromium keeps trying to reach the vendor's services, which a closed
network refuses many times per start.
"""

CHROMIUM_ARGS: list[str] = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
