"""``wpconsole bringup``: first contact with the real drives (scan, configuration, a guarded jog), a report,
and the check that lets ``serve --require-bringup`` refuse to start without a passing one."""
