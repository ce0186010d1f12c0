"""dfgat's Hydra configs. The tree lives at the top of the repository (conf/); the build installs it as
the package `dfgat.conf` (setup.py's package_dir), so one copy in git serves a checkout and a wheel."""
