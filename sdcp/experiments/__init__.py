"""End-to-end experiments: the paper's Table 1 for this project (`sdcp reproduce`)."""
