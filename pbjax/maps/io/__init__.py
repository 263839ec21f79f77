"""External map formats and the dataset file format."""

__all__: list = []
