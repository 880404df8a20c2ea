"""coi's Python side of the shared-memory contract: join a running coi deployment from Python.

- `payloads`: ctypes mirrors of every payload of `docs/payloads.md` (checked against the Rust
  types by `tests/tests/python_plugin.rs`), with each service's settings;
- `deployment`: open a deployment's services the way every coi process does (prefix, names,
  the event service paired with each, waking on notifications);
- `worker`: the goal-producer process that takes imaginator-proc's place when a task file says
  `producer = "python"` and names a plugin class (`plugin = "module:Class"`);
- `text_prior`: an example plugin, the committed text prior in numpy;
- `watch`: an example subscriber that prints what a running deployment does.

Only numpy and the `iceoryx2` bindings (PyPI, the 0.10 line of the Rust crate) are needed.
"""
