"""slosh: low-g propellant slosh simulations of spacecraft, as a library and a service."""

__version__ = "0.1.0"
