"""The add-on's typed properties and preferences."""
