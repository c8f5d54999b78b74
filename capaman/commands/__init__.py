"""The bodies of the ``capaman`` commands, one module per command or pair of commands that share
their work; :mod:`capaman.session` is the preamble they share."""
