from glob import glob

from setuptools import find_packages, setup

package_name = "atom_previz"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/config/scenes", glob("config/scenes/*.yaml")),
        ("share/" + package_name + "/config/controllers", glob("config/controllers/*.json")
         + glob("config/controllers/*.yaml")),
        ("share/" + package_name + "/config/parts", glob("config/parts/*.yaml")),
        ("share/" + package_name + "/config/meshes", glob("config/meshes/*.stl")),
        ("share/" + package_name + "/config/foxglove", glob("config/foxglove/*.json")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="atom_previz developers",
    maintainer_email="dev@atom-previz.invalid",
    description="Previsualization in robotics with atoms.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "sim = atom_previz.commands.sim:console",
            "controller = atom_previz.commands.controller:console",
            "play = atom_previz.commands.play:console",
        ],
    },
)
