"""The command line (`jaxkin demo | ik | replay | bench`): `main` parses and dispatches,
`ik` and `replay` are the batch commands, `demo` the course pipeline."""
