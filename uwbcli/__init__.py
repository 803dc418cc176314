"""uwb: IR-UWB indoor localization from two-way-ranging logs.

The package is laid out as the pipeline (docs/architecture.md): ``cli`` (click only) -> the stages ``record``,
``calibrate``, ``localize``, ``bench``, ``simulate`` -> ``algorithms`` (the methods, arrays only) and ``io``
(formats and devices) -> ``model`` (shared types) and ``errors``. The library never prints; ``uwbcli.cli`` owns
stdout and stderr.
"""

__version__ = "0.2.0.dev0"
