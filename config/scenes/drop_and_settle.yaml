description: "Robotics scene: a box, a ball and a meshed pebble (config/meshes/pebble.stl) dropped onto a floor plane under gravity; they bounce off it and each other, and damping brings them to rest"
tau: 0.01
steps: 1500
gravity: [0, 0, -9.81]
planes:
  - {name: floor, point: [0, 0, 0], normal: [0, 0, 1]}
components:
  - name: box
    shape: {box: {size: [4, 4, 4]}}
    pose: {position: [0, 0, 4], rpy: [0, 0.3, 0.2]}
    bonds: {within: 2.9}
    damping: 0.01
  - name: ball
    shape: {sphere: {radius: 4}}
    pose: {position: [2.5, 0.5, 13]}
    bonds: {within: 2.9}
    damping: 0.01
  - name: pebble
    mesh: {file: ../meshes/pebble.stl}
    pose: {position: [-7.5, 0, 7], rpy: [0.4, 0.5, 0]}
    bonds: {within: 2.9}
    damping: 0.01
collide: all
