"""Plugins through entry points: the installed packages register; one that cannot import is skipped."""

import logging

from refm_opt import plugins


def test_installed_plugins_register_commands_hooks_and_the_encoder():
    reg = plugins.registry()
    assert {"eval", "train-encoder"} <= set(reg.commands)
    assert reg.report_hooks and all(callable(h) for h in reg.report_hooks)
    assert reg.semantic_model is not None and reg.semantic_model().name


class _EntryPoint:
    def __init__(self, name, register=None, error=None):
        self.name, self._register, self._error = name, register, error

    def load(self):
        if self._error:
            raise self._error
        return self._register


def test_a_plugin_whose_extra_is_missing_is_skipped_with_a_log_line(monkeypatch, caplog):
    def register(reg):
        reg.commands["hello"] = ("say hello", lambda p: None, lambda a: 0)

    eps = [_EntryPoint("broken", error=ImportError("no module named ray")), _EntryPoint("fine", register)]
    monkeypatch.setattr(plugins, "entry_points", lambda group: eps if group == "refm.plugins" else [])
    with caplog.at_level(logging.INFO, logger="refm_opt.plugins"):
        reg = plugins.registry.__wrapped__()
    assert set(reg.commands) == {"hello"} and "plugin broken not loaded" in caplog.text
