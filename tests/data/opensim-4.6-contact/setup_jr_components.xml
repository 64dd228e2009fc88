<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40600">
	<AnalyzeTool name="joint_reaction_components">
		<model_file>2D_gait.osim</model_file>
		<replace_force_set>false</replace_force_set>
		<force_set_files>reserve_actuators_components.xml</force_set_files>
		<results_directory>.</results_directory>
		<output_precision>15</output_precision>
		<initial_time>0</initial_time>
		<final_time>0.47008941</final_time>
		<solve_for_equilibrium_for_auxiliary_states>false</solve_for_equilibrium_for_auxiliary_states>
		<AnalysisSet name="Analyses">
			<objects>
				<JointReaction name="jr">
					<on>true</on>
					<start_time>0</start_time>
					<end_time>0.47008941</end_time>
					<step_interval>1</step_interval>
					<in_degrees>true</in_degrees>
					<forces_file>so_components_force_actuators.sto</forces_file>
					<joint_names> All</joint_names>
					<apply_on_bodies> child</apply_on_bodies>
					<express_in_frame> ground</express_in_frame>
				</JointReaction>
			</objects>
			<groups />
		</AnalysisSet>
		<ControllerSet name="Controllers">
			<objects />
			<groups />
		</ControllerSet>
		<external_loads_file />
		<states_file />
		<coordinates_file>coordinates.mot</coordinates_file>
		<speeds_file />
		<lowpass_cutoff_frequency_for_coordinates>-1</lowpass_cutoff_frequency_for_coordinates>
	</AnalyzeTool>
</OpenSimDocument>
