<?xml version="1.0" encoding="utf-8"?>
<!-- Stiff case: a spot light with a 0.1 degree cutoff (0.05 degree beam) 1 above a plane: a disc of radius 1.7e-3. -->
<scene version="3.0.0">
    <integrator type="direct"/>
    <sensor type="perspective">
        <float name="fov" value="10"/>
        <float name="near_clip" value="0.0001"/>
        <float name="far_clip" value="10000.0"/>
        <transform name="to_world">
            <lookat origin="0, 0.05, 0" target="0, 0, 0" up="0, 0, -1"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="64"/><integer name="height" value="48"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="diffuse" id="ground"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf>
    <shape type="rectangle" id="plane">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="2"/>
            <translate y="0.0"/>
        </transform>
        <ref id="ground"/>
    </shape>
    <emitter type="spot" id="pin">
        <transform name="to_world">
            <lookat origin="0, 1, 0" target="0, 0, 0" up="0, 0, 1"/>
        </transform>
        <float name="cutoff_angle" value="0.1"/>
        <float name="beam_width" value="0.05"/>
        <rgb name="intensity" value="1e4, 1e4, 1e4"/>
    </emitter>
</scene>
