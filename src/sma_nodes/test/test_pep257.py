# Copyright 2015 Open Source Robotics Foundation, Inc.
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

from ament_pep257.main import main
import pytest

# The package's docstrings say what and why in a summary that may wrap onto a second line, with
# the closing quotes on the last line of text, and name things as they are spelled (rclpy,
# CVaR, ``run()``): so not D205/D400/D415 (a one-line summary ending in a period), D209 (closing
# quotes on a line of their own), D213 (summary on the second line), D401 (imperative mood),
# D402/D403 (no signature-like or lower-case first word). setup.cfg's [flake8] ignores the same.
DOCSTRING_LAYOUT = ['D205', 'D209', 'D213', 'D400', 'D401', 'D402', 'D403', 'D415']


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=['.', 'test', '--add-ignore', *DOCSTRING_LAYOUT])
    assert rc == 0, 'Found code style errors / warnings'
