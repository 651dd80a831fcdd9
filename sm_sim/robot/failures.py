"""Why a sample fails, why a message is rejected, and what to change about each: the bridge's
words for a run that stops (its reason and its fix), counted under these names."""
from __future__ import annotations

# Why a sample (one command) failed; a discarded pair is counted under its failed half's reason.
SAMPLE_FAILURES = ("timeout", "joint_missing", "invalid_joint_state", "zero_stamp", "clock_skew", "latency",
                   "sensation_missing", "invalid_reading", "ground_truth_missing", "preempted", "moved")
# Why an input message was rejected (it changes nothing else).
MESSAGE_REJECTS = ("joint_missing", "invalid_joint_state", "stamp_backwards", "zero_stamp", "invalid_reading",
                   "invalid_ground_truth")

# What to do about a run whose samples all fail, by the reason (see :meth:`Pairer.diagnosis`).
FIXES = {
    "timeout": "the arm never settled within settle.timeout: check that the controller moves on the command "
               "topic, and that settle.position_tolerance and settle.velocity_threshold suit its encoders",
    "joint_missing": "the joint states do not name every joint of joints.names (or split messages do not meet "
                     "within joint_states.stamp_bound): compare joints.names with the names the driver publishes",
    "invalid_joint_state": "the joint states carry NaN positions or mismatched arrays: check the arm's driver",
    "zero_stamp": "a stream has zero header stamps (its driver does not stamp): set stamp_source: arrival "
                  "for it (joint_states, sensation or ground_truth)",
    "clock_skew": "the sensor's stamps run ahead of the joint states' by more than clock.max_skew (its clock is "
                  "ahead: a reading taken before settling would look as if taken after): synchronise the "
                  "machines' clocks (chrony, PTP), or set sensation.stamp_source: arrival if its stamps are wrong",
    "latency": "the sensor's messages arrive later after their stamps than the joint states' do, by more than "
               "sensation.max_latency: a slow link or a loaded driver (or a clock that runs behind); stamps that "
               "are right still pair correctly, later: raise sensation.max_latency (and settle.sensation_timeout "
               "above it), or find what delays the sensor's messages (stamp_source: arrival would make it worse)",
    "sensation_missing": "no sensation stamped after settling arrived within settle.sensation_timeout: check the "
                         "sensor's topic and rate, and whether its clock runs behind the joint states'",
    "invalid_reading": "the readings are unusable (NaN or out-of-range rays, wrong size or encoding): check "
                       "sensation.size, or set sensation.invalid_rays",
    "ground_truth_missing": "no ground-truth position stamped after settling: check ground_truth.topic",
    "preempted": "a new command came before the arm settled: is another node commanding the arm?",
    "moved": "the arm moved on before a sensation stamped during its rest arrived (segmentation: stillness): "
             "rests must last longer than the sensor's period; check the sensor's rate, or lower settle.settle_time",
}
