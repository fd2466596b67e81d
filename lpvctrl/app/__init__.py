"""Layer 6, applications: the command line (cli, one module per command family), the examples
table and file-level API (api), and the paper's figures. Nothing below imports this layer."""
