<?xml version="1.0" encoding="utf-8"?>
<!-- Stiff case: a diffuse plane seen at 89.9 degrees from its normal (image centre) under a directional light at 89.9 degrees. -->
<scene version="3.0.0">
    <integrator type="direct"/>
    <sensor type="perspective">
        <float name="fov" value="4"/>
        <float name="near_clip" value="0.0001"/>
        <float name="far_clip" value="100000.0"/>
        <transform name="to_world">
            <lookat origin="0, 0.0174533102, 0" target="0, 0, 10" up="0, 1, 0"/>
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
            <scale value="1000"/>
            <translate y="0.0"/>
        </transform>
        <ref id="ground"/>
    </shape>
    <emitter type="directional" id="sun">
        <vector name="direction" value="0, -0.00174532837, 0.999998477"/>
        <rgb name="irradiance" value="500, 500, 500"/>
    </emitter>
</scene>
