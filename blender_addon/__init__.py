"""scan2sim inside Blender: properties, operators, panels and scene builders.
Importing this package needs no bpy; its submodules do (cli.py builds the extension zip)."""
