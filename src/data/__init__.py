"""Datasets: loaders that return `Splits` of `SeriesSet`s, batching and cropping."""
