"""The `wmm service | up | down | status` commands, one module each, sharing `common`."""
