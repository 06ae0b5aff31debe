"""FINO-Net (RGB branch): configuration, model and its class-weighted loss."""

from .configuration_fino_net import FinoNetConfig
from .modeling_fino_net import ConvLSTM, ConvLSTMCell, FinoNet, fino_net_loss, inverse_frequency_weights

__all__ = ["ConvLSTM", "ConvLSTMCell", "FinoNet", "FinoNetConfig", "fino_net_loss", "inverse_frequency_weights"]
