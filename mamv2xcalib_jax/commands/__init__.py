"""The subcommands of ``mamv2xcalib``: one module each (``HELP``, ``add_arguments``, ``run``), sharing
``commands.common``. Nothing below this package imports it."""
