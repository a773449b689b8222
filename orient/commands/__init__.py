"""One module per `orient` sub-command, each with `add_arguments(parser)` and `run(args) -> int`."""
