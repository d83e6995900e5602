# The WAAM stack on the official ROS 2 Jazzy image: dependencies from the package.xml files
# through rosdep, the Python-only ones (torch CPU, osqp, rosbags, pymodbus) pinned from
# requirements.lock with pip, then the workspace built with colcon.
#   docker build -f docker/Dockerfile -t waam:jazzy .
FROM ros:jazzy

ENV DEBIAN_FRONTEND=noninteractive
WORKDIR /ws
COPY waam_interfaces src/waam_interfaces
COPY waam_model src/waam_model
COPY waam_controller src/waam_controller
COPY waam_sim_hw src/waam_sim_hw
COPY waam_scanner src/waam_scanner
COPY waam_tools src/waam_tools
COPY requirements.lock /tmp/requirements.lock

# The pip-only keys are installed below at the versions of requirements.lock.
RUN apt-get update \
 && rosdep update --rosdistro jazzy \
 && rosdep install --from-paths src --ignore-src -y --rosdistro jazzy \
      --skip-keys "python3-torch python3-osqp-pip python3-rosbags-pip python3-pymodbus-pip" \
 && apt-get install -y --no-install-recommends python3-pip \
 && grep -E '^(torch|osqp|rosbags|pymodbus|tqdm|psutil)==' /tmp/requirements.lock > /tmp/pip.txt \
 && pip3 install --break-system-packages -r /tmp/pip.txt \
 && rm -rf /var/lib/apt/lists/*

RUN . /opt/ros/jazzy/setup.sh && colcon build --event-handlers console_direct-

COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "launch", "waam_tools", "waam_sim.launch.py"]
