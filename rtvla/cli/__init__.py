"""The `rtvla` command line: one module per subcommand."""
