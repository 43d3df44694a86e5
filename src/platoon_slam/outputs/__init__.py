"""What a mapping run leaves: each mode's map folder (platoon.py, single_robot.py,
stop_and_go.py write them; map_folder.py reads any kind back), the figures in it (figures.py)
and the other tools' formats (export.py)."""
