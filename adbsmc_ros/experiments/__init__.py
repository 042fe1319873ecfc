"""Only the offline 2-DOF runner's C closed loop (_loop_kernels.c, loaded by adbsmc_ros.offline.two_dof) until
it moves to adbsmc_ros/offline/; every Python module moved to the packages of docs/architecture.md."""
