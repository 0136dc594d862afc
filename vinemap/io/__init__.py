"""File I/O: tiles, masks, models and map files.  Nothing else touches paths."""
