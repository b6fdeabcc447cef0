"""demo2robot: robot learning of manipulation actions from observed human demonstrations."""

__version__ = "0.1.0"
