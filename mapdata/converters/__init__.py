"""Dataset converters: one folder per dataset behind `base.DatasetConverter`, see `registry`."""
