"""The application: the main job (`hsim reproduce`) and the `hsim` / `certify` command lines, above both libraries."""
