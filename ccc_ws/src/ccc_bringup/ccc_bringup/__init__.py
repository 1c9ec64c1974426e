# SPDX-License-Identifier: Apache-2.0
"""ccc_bringup."""
