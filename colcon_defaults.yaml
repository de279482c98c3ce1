# colcon stops looking for packages in a folder that is a package itself (the repository root is
# gomp_ros), so gomp_interfaces/ has to be named: plain `colcon build` / `colcon list` / `colcon test`
# at the root then find both packages.
build:
  base-paths: [".", "gomp_interfaces"]
list:
  base-paths: [".", "gomp_interfaces"]
test:
  base-paths: [".", "gomp_interfaces"]
graph:
  base-paths: [".", "gomp_interfaces"]
info:
  base-paths: [".", "gomp_interfaces"]
