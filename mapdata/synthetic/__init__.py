"""Writers of small synthetic datasets in the official formats, synthetic cache samples and road scenes."""
