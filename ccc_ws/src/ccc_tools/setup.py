# SPDX-License-Identifier: Apache-2.0
from setuptools import find_packages, setup

package_name = "ccc_tools"

setup(
    name=package_name,
    version="0.2.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="ccc developers",
    maintainer_email="ccc@example.org",
    description="Offline and analysis tools.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "bag_recorder = ccc_tools.bag_recorder:main",
            "ccc_report = ccc_tools.report:main",
            "ccc_experiment = ccc_tools.offline_experiment:main",
            "ccc_tuning = ccc_tools.tuning:main",
            "ccc_reindex = ccc_tools.reindex:main",
        ],
    },
)
