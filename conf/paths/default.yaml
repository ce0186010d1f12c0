# Where things live. Relative paths resolve against the directory a command is started from;
# set DFGAT_HOME to keep data and logs in one place wherever you start.
root_dir: ${oc.env:DFGAT_HOME,.}
data_dir: ${paths.root_dir}/data
log_dir: ${paths.root_dir}/logs
output_dir: ${hydra:runtime.output_dir}
# the pair lists of the chosen data and protocol (dfgat-pairs writes them; synth has no protocol and
# never reads this)
pairs_dir: ${paths.data_dir}/pairs/${data.name}/${oc.select:protocol.name,''}
