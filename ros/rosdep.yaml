# rosdep definitions of the dependencies of ttimpact_ros that rosdistro's rosdep/python.yaml
# does not define (ros/package.xml names them). Add this file to rosdep's sources once:
#   echo "yaml file://$PWD/ros/rosdep.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-ttimpact.list
#   rosdep update
# (docs/workspace.md). Keys follow rosdistro's rules: python3-<name> for a distribution
# package, python3-<PyPI name>-pip where only pip has it.
python3-cma-pip:
  '*':
    pip:
      packages: [cma]
python3-lz4:
  debian: [python3-lz4]
  fedora: [python3-lz4]
  ubuntu: [python3-lz4]
  osx:
    pip:
      packages: [lz4]
python3-backports-zstd-pip:
  '*':
    pip:
      packages: [backports.zstd]
