"""TP-VQA: settings, the skills' grounded preconditions and effects, their questions, and the VQA answerer."""

from .configuration_tp_vqa import TPVQAConfig
from .modeling_tp_vqa import QUESTIONS, SKILLS, VQAAnswerer, frame_condition, ground, question

__all__ = ["QUESTIONS", "SKILLS", "TPVQAConfig", "VQAAnswerer", "frame_condition", "ground", "question"]
