"""Backends: each compiles a validated `snnir` network into something that runs.

Every backend is one folder with one `compile()` entry point (an executor: a controller in
this process) or `write_target()` (a target: an artefact on disk). `backends.registry` names
them all, with their options, and is the one way in for every caller:

    from backends import registry
    ctl = registry.compile(net, "cpu-fixed")          # backends.cpu.compile(net, mode="fixed")
    registry.write(net, "nir", "snn.nir")

Entries are resolved lazily, so that a Pi without lava or torch never imports them.
"""
