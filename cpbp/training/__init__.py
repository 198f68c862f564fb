"""Lightning modules that train the networks of cpbp."""
