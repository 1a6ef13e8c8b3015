"""Reading and writing: pose-track files, demonstration directories, atomic output."""
