"""What a mapping run leaves: the map folder (writer.py writes it, map_folder.py reads any kind
back) and the other tools' formats (export.py)."""
