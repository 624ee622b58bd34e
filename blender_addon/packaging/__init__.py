"""The extension zip and `scan2sim addon build`."""
