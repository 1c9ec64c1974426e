# SPDX-License-Identifier: Apache-2.0
"""Commissioning: identify a stage through the nodes and design its controller from the model."""
