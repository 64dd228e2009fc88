<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40600">
	<ForceSet name="reserves">
		<objects>
			<CoordinateActuator name="reserve_pelvis_tilt">
				<coordinate>pelvis_tilt</coordinate>
				<optimal_force>100.0</optimal_force>
			</CoordinateActuator>
			<CoordinateActuator name="reserve_pelvis_tx">
				<coordinate>pelvis_tx</coordinate>
				<optimal_force>100.0</optimal_force>
			</CoordinateActuator>
			<CoordinateActuator name="reserve_pelvis_ty">
				<coordinate>pelvis_ty</coordinate>
				<optimal_force>100.0</optimal_force>
			</CoordinateActuator>
			<CoordinateActuator name="reserve_lumbar">
				<coordinate>lumbar</coordinate>
				<optimal_force>200.0</optimal_force>
			</CoordinateActuator>
			<CoordinateActuator name="reserve_hip_flexion_l">
				<coordinate>hip_flexion_l</coordinate>
				<optimal_force>200.0</optimal_force>
			</CoordinateActuator>
			<CoordinateActuator name="reserve_hip_flexion_r">
				<coordinate>hip_flexion_r</coordinate>
				<optimal_force>200.0</optimal_force>
			</CoordinateActuator>
			<CoordinateActuator name="reserve_knee_angle_l">
				<coordinate>knee_angle_l</coordinate>
				<optimal_force>200.0</optimal_force>
			</CoordinateActuator>
			<CoordinateActuator name="reserve_knee_angle_r">
				<coordinate>knee_angle_r</coordinate>
				<optimal_force>200.0</optimal_force>
			</CoordinateActuator>
			<CoordinateActuator name="reserve_ankle_angle_l">
				<coordinate>ankle_angle_l</coordinate>
				<optimal_force>200.0</optimal_force>
			</CoordinateActuator>
			<CoordinateActuator name="reserve_ankle_angle_r">
				<coordinate>ankle_angle_r</coordinate>
				<optimal_force>200.0</optimal_force>
			</CoordinateActuator>
		</objects>
	</ForceSet>
</OpenSimDocument>
