"""Files that lose nothing and stores that resume: `atomic` (whole-or-nothing writes, errors that
name the file), `journal` (the resumable JSON-lines journal) and `settings` (how two runs' settings
differ)."""
