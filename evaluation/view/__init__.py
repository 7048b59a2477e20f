"""Browser pages of results: ``refm view`` (results side by side, hits and metrics) and ``refm study``
(blind ranking). Pages are self-contained HTML with the vendored three.js (``vendor/``)."""
