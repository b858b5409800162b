"""The console process: the REST/WebSocket app, the hub (token + lease), the operator page's port, the live
publishers, and the clients of the control process and the recorder. Imports neither of them."""
