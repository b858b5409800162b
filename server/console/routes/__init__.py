"""The REST API as FastAPI routers, one per concern; ``server.console.app.create_app`` includes them all.

``deps``: the dependencies every router shares (the hub, the recordings, token and lease checks, each
run once per request); ``state``: health, config, state, lock status; ``control``: the control lock;
``arm``: arm actions, mode and gains; ``sim``: the simulated world; ``recordings``: MCAP recordings;
``fixtures``: virtual fixtures and the stability guard; ``collision``: whole-arm contact detection.
"""
