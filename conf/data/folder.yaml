# Scan folders with their own ground-truth pairs (dfgat.data.scan_folders): one drive (DIR/velodyne/ or
# scans in DIR, and DIR/pairs.jsonl | pairs.csv | pairs.tsv) or a folder of such drives, evaluated
# per drive and overall. Any format read_points reads; pairs rows `i j T_i_j` (scan j -> scan i).
#   dfgat-eval data=folder data.root=/data/my_drives
#   dfgat-eval data=folder data.root=/data/my_drive data.min_fitness=0 robustness=true
name: folder
type: folder
root: ???
min_fitness: 0.3        # pairs whose recorded ICP fitness (fitness / fit03) is below this are left out
max_pairs_per_set: null # at most this many pairs per drive, evenly spaced over its list; null = all
sequences: []           # none: the pairs files say which scans pair
splits: {train: [], val: [], test: []}
