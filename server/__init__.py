"""Everything that drives the engine from outside: command line, exports, viewer, REST API."""
